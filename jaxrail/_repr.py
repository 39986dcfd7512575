"""Value-showing ``__repr__`` helpers for result modules (`CriticalSpeed`, `Modes`, `Solution`).

Results are equinox modules, whose default repr shows array shapes only.  These helpers
print the values of concrete arrays (a few significant digits, batches abbreviated) and
fall back to the shape for tracers (a repr inside ``jit``).
"""

from __future__ import annotations

import numpy as np

from jaxrail._validate import concrete  # noqa: F401  (used by the result reprs)


def fmt(x, spec: str = ".4g", unit: str = "") -> str:
    """One value (``f"{x:spec}"``) or a short array of them, with a unit; tracers by shape."""
    a = concrete(x)
    if a is None:
        return f"<traced {getattr(x, 'shape', ())}>"
    suffix = f" {unit}" if unit else ""
    if a.ndim == 0:
        return f"{a.item():{spec}}{suffix}"
    flat = a.ravel()
    items = [f"{v:{spec}}" if not isinstance(v, str) else v for v in flat[:6].tolist()]
    more = f", … ({flat.size} values, shape {a.shape})" if flat.size > 6 else ""
    return "[" + ", ".join(items) + more + "]" + suffix
