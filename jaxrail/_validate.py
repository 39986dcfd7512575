"""`validate(tree)`: run every construction check of the ``equinox`` modules in a pytree.

Constructors check their (concrete) inputs in ``__check_init__``; ``eqx.tree_at`` and
``jax.tree.map`` build new modules without running it.  `validate` walks a tree (modules,
their fields -- static ones too --, lists, tuples and dicts) and runs each module's
``__check_init__`` of every class in its MRO, so a changed design is checked the same way
as a new one.  Traced leaves are skipped by the checks themselves (no Python control flow
on traced values): under ``jit``/``vmap`` callers turn the same conditions into statuses.

`traced_valid(tree)` is that status: it runs the same checks while collecting, for every
traced leaf, the predicate the eager check would have raised on (`note_traced`), and
returns their conjunction as a traced boolean (``True`` when every leaf is concrete: those
were checked eagerly).  The predicates are the strict ones -- finite, and > 0 where the
field must be strictly positive (masses, inertias, radii, positive stiffnesses), plus the
convergence of contact tables --; sign bounds of fields that may be zero (dampings,
stiffnesses >= 0) and interval bounds are checked eagerly only, so central differences
through a jitted function may step a zero-valued leaf to a small negative value.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx

__all__ = ["validate", "skip_validation", "traced_valid", "note_traced", "has_tracer", "concrete"]

_SKIP = [0]
_COLLECT: list[list] = []


class skip_validation:
    """Context manager: `validate` does nothing inside it (for internal probes of
    deliberately perturbed models, e.g. the random rescalings of `jacobian_sparsity`)."""

    def __enter__(self):
        _SKIP[0] += 1

    def __exit__(self, *exc):
        _SKIP[0] -= 1
        return False


def _checks(node) -> None:
    for cls in reversed(type(node).__mro__):
        check = cls.__dict__.get("__check_init__")
        if check is not None:
            check(node)


def validate(tree, *, _depth: int = 0, _seen: set | None = None):
    """Run the construction checks of every module in ``tree`` (``ValueError`` naming the
    field); returns ``tree`` unchanged, so ``model = validate(eqx.tree_at(...))`` works."""
    if _SKIP[0]:
        return tree
    seen = set() if _seen is None else _seen
    if _depth > 16 or id(tree) in seen:
        return tree
    if isinstance(tree, eqx.Module):
        seen.add(id(tree))
        for f in dataclasses.fields(tree):
            v = getattr(tree, f.name, None)
            if isinstance(v, (eqx.Module, list, tuple, dict)):
                validate(v, _depth=_depth + 1, _seen=seen)
        _checks(tree)
    elif isinstance(tree, (list, tuple)):
        for v in tree:
            if isinstance(v, (eqx.Module, list, tuple, dict)):
                validate(v, _depth=_depth + 1, _seen=seen)
    elif isinstance(tree, dict):
        for v in tree.values():
            if isinstance(v, (eqx.Module, list, tuple, dict)):
                validate(v, _depth=_depth + 1, _seen=seen)
    return tree


def note_traced(predicate) -> None:
    """Record the traced ``predicate`` (True where valid) of a check that could not run on a
    traced leaf; a no-op unless `traced_valid` is collecting."""
    if _COLLECT:
        _COLLECT[-1].append(predicate)


def traced_valid(tree):
    """A traced boolean scalar: every check of `validate` (and of ``tree.validate()`` where
    the tree has one) holds on the traced leaves of ``tree`` (see the module docstring).

    Cheap: a few elementwise comparisons, built once at trace time.  Callers fold it into
    their status (``INVALID_INPUT``) and NaN the numbers of an invalid member."""
    import jax.numpy as jnp

    _COLLECT.append([])
    try:
        own = getattr(tree, "validate", None)
        if callable(own) and isinstance(tree, eqx.Module):
            own()
        else:
            validate(tree)
    finally:
        preds = _COLLECT.pop()
    ok = jnp.asarray(True)
    for p in preds:
        ok = ok & jnp.all(p)
    return ok


def has_tracer(tree) -> bool:
    """True when a leaf of ``tree`` is a JAX tracer (under jit/vmap/grad): only then can
    `traced_valid` be False, so callers skip the gate (and keep their programs unchanged)
    for concrete inputs, which the eager checks have already validated."""
    import jax

    return any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def concrete(x):
    """``np.asarray(x)``, or None for a tracer or another value with no concrete array.

    A tracer is recognised before the conversion is tried: JAX builds the message of a
    failed conversion by walking the whole program traced so far, which made the ~280
    parameter checks of the high-speed car cost 16 s of a 24 s `critical_speed` trace."""
    import jax
    import numpy as np

    if isinstance(x, jax.core.Tracer):
        return None
    try:
        return np.asarray(x)
    except Exception:  # other abstract values
        return None
