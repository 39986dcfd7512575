"""`load_rsgeo`: contact tables in the RSGEO format (wheel/rail geometry with tabulated patch data).

The RSGEO format is the contact table of the DYTSI code (D. Bigoni, DTU; described in
``shared/data/peer-dytsi/MODEL.md`` §2.4 and its README): a line ``#`` that opens the table,
a line of 13 quoted column names, then one row per lateral wheelset shift y, 13
whitespace-separated numbers in SI units:

====  =======================  ===========================================================
col   header                   meaning
====  =======================  ===========================================================
1     ``rh(51)``               lateral wheelset shift y [m] (uniform, increasing)
2     ``Normalforce``          static normal load N0 [N]
3     ``DATAN(TANDJA(1,1))``   contact angle delta [rad]
4, 5  ``a(1,1)``, ``b(1,1)``   contact-ellipse semi-axes, rolling direction / lateral [m]
6     ``BJA(2,1,1)+0,75``      lateral contact position on the wheel from the wheelset
                               centre, a_w [m] (the wheel's own coordinate + 0.75 m)
7     ``R0J(1,1)``             rolling radius r [m]
8-10  ``c11``, ``c22``, ``c23``  Kalker's creep coefficients [-]
11    ``BJA(3,1,1)``           vertical contact position [m] (read, not used)
12    ``Penetration``          static normal penetration q0 [m]
13    (last)                   unused (overwritten by DYTSI)
====  =======================  ===========================================================

The table describes the **left** wheel at shift y (y positive to the left, as in jaxrail);
the right wheel uses the same table at -y (a symmetric profile pair; DYTSI
``WheelSetComponent.cpp:779-791``).  `load_rsgeo` maps it to a `ContactTable` on the part
of the grid that is symmetric about y = 0 (so that both wheels are read at nodes):

* r_left(y) = r(y), r_right(y) = r(-y), delta_r = r_left - r_right;
* contact_angle_left(y) = delta(y), contact_angle_right(y) = delta(-y) (jaxrail's sign:
  positive when the normal leans toward the track centre, i.e. on the flange);
* y_contact_left = y + a_w(y), y_contact_right = y - a_w(-y); wheel_contact = a_w - 0.75 m
  (the wheel profile coordinate, positive toward the field side); rail_contact the same
  position from the rail reference at +-0.75 m, positive toward the field side;
* roll(y), z(y): the rigid-contact constraint, which the format does not tabulate, from
  integrating the no-penetration conditions of both contacts (material points of wheel and
  rail have no relative normal velocity), which give, with t = tan(delta),

      droll/dy = (t_L + t_R) / (a_wL + a_wR - t_L r_L - t_R r_R),
      dz/dy    = t_L - droll/dy (a_wL - t_L r_L),

  (trapezoidal rule on the table's grid, zero at y = 0);
* the patch (`ContactPatch`): a, b, C11, C22, C23, N0 and q0 for the left wheel at y and
  the right wheel at -y; C33 = 0 (not in the format; DYTSI applies no spin moment);
* curvatures are zero: the format has none, and the model uses the patch instead of the
  Hertz ellipse.

The fields are interpolated by natural cubic splines, as DYTSI interpolates every column
(GSL ``cspline``); no contact-point jumps are marked.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from jaxrail.contact.table import ContactTable

__all__ = ["load_rsgeo", "RSGEO_COLUMNS"]

#: Quantity of each RSGEO column, in file order (see the module docstring).
RSGEO_COLUMNS = ("y", "normal_load", "contact_angle", "a", "b", "wheel_contact", "rolling_radius", "c11", "c22",
                 "c23", "vertical_contact", "penetration", "unused")

_STEP_RTOL = 1e-6  # relative tolerance on the uniform y step


def load_rsgeo(path: str | Path, *, tape_circle: float = 0.75, name: str | None = None) -> ContactTable:
    """Read an RSGEO contact table (one table) into a `ContactTable` with a tabulated patch.

    Args:
        path: the RSGEO file (e.g. ``shared/data/peer-dytsi/RSGEO_1o40.dat``).
        tape_circle: lateral position of the wheel's tape circle from the wheelset centre [m]
            (the format's column 6 is the wheel coordinate + 0.75 m); only the reported
            wheel/rail contact positions use it.
        name: table name (default: the file name).

    Returns:
        A `ContactTable` on the grid nodes with |y| <= min(-y_first, y_last), with
        ``patch`` set; r0_left = r0_right = r(0).  See the module docstring for the mapping.

    Raises:
        ValueError: naming the line and column, for a missing ``#`` or header line, a row
            with other than 13 columns, a number that does not parse or is not finite, y not
            increasing or not uniform, a negative or zero a, b, N0 or q0, y = 0 not a node,
            or a second table in the file.
    """
    path = Path(path)
    header, data = _read(path)
    y = data[:, 0]
    h = y[1] - y[0]
    i0 = int(np.argmin(np.abs(y)))
    if abs(y[i0]) > _STEP_RTOL * h:
        raise ValueError(f"{path}: column 1 ({header[0]!r}): y = 0 is not a node of the grid (nearest "
                         f"{y[i0]:.6g} m); the right wheel reads the table at -y, so the grid must be "
                         "symmetric about 0")
    k = min(i0, y.size - 1 - i0)
    if k < 2:
        raise ValueError(f"{path}: column 1 ({header[0]!r}): the grid has fewer than 2 nodes on one side of "
                         "y = 0")
    rows = data[i0 - k:i0 + k + 1]
    yy = rows[:, 0]
    col = {q: rows[:, j] for j, q in enumerate(RSGEO_COLUMNS)}
    mirror = {q: v[::-1] for q, v in col.items()}           # the right wheel: the table at -y
    r_l, r_r = col["rolling_radius"], mirror["rolling_radius"]
    d_l, d_r = col["contact_angle"], mirror["contact_angle"]
    aw_l, aw_r = col["wheel_contact"], mirror["wheel_contact"]
    roll, z = _constraint(yy, k, r_l, r_r, d_l, d_r, aw_l, aw_r)
    zero = np.zeros_like(yy)
    y_cl, y_cr = yy + aw_l, yy - aw_r
    fields = dict(
        delta_r=r_l - r_r, r_left=r_l, r_right=r_r, contact_angle_left=d_l, contact_angle_right=d_r,
        roll=roll, z=z, wheel_contact_left=aw_l - tape_circle, wheel_contact_right=aw_r - tape_circle,
        rail_contact_left=y_cl - tape_circle, rail_contact_right=-y_cr - tape_circle,
        y_contact_left=y_cl, y_contact_right=y_cr,
        curvature_wheel_left=zero, curvature_wheel_right=zero, curvature_rail_left=zero,
        curvature_rail_right=zero,
    )
    patch = {}
    for q, key in (("a", "a"), ("b", "b"), ("c11", "c11"), ("c22", "c22"), ("c23", "c23"),
                   ("normal_load", "normal_load"), ("penetration", "penetration")):
        patch[f"{q}_left"], patch[f"{q}_right"] = col[key], mirror[key]
    patch["c33_left"] = patch["c33_right"] = zero
    r0 = col["rolling_radius"][k]
    return ContactTable.from_arrays(yy, name=name or path.name, r0_left=r0, r0_right=r0, patch=patch, **fields)


def _constraint(y, k, r_l, r_r, d_l, d_r, aw_l, aw_r):
    """Roll [rad] and axle height [m] of a wheelset on its rails, zero at node k (y = 0).

    From the two no-penetration conditions (see the module docstring), integrated with the
    trapezoidal rule."""
    t_l, t_r = np.tan(d_l), np.tan(d_r)
    droll = (t_l + t_r) / (aw_l + aw_r - t_l * r_l - t_r * r_r)
    dz = t_l - droll * (aw_l - t_l * r_l)

    def integral(f):
        c = np.concatenate([[0.0], np.cumsum(0.5 * (f[1:] + f[:-1]) * np.diff(y))])
        return c - c[k]

    return integral(droll), integral(dz)


def _read(path: Path) -> tuple[tuple[str, ...], np.ndarray]:
    """(header names, data (n, 13)) of the one table in an RSGEO file, checked line by line."""
    ncol = len(RSGEO_COLUMNS)
    lines = path.read_text().splitlines()
    it = ((i + 1, ln.strip()) for i, ln in enumerate(lines))
    it = ((i, ln) for i, ln in it if ln)
    first = next(it, None)
    if first is None or not first[1].startswith("#"):
        where = "the file is empty" if first is None else f"line {first[0]} is {first[1][:40]!r}"
        raise ValueError(f"{path}: an RSGEO table starts with a line '#'; {where}")
    hdr = next(it, None)
    if hdr is None:
        raise ValueError(f"{path}: line {first[0] + 1}: missing the header line of {ncol} column names")
    header = tuple(t.strip('"') for t in hdr[1].split())
    if len(header) != ncol:
        raise ValueError(f"{path}: line {hdr[0]}: the header has {len(header)} column names, expected {ncol}")
    rows, linenos = [], []
    for lineno, ln in it:
        if ln.startswith("#"):
            raise ValueError(f"{path}: line {lineno}: a second table ('#'); only one contact table per file "
                             "is supported")
        tokens = ln.split()
        if len(tokens) != ncol:
            raise ValueError(f"{path}: line {lineno}: {len(tokens)} columns, expected {ncol}")
        row = []
        for j, tok in enumerate(tokens):
            try:
                v = float(tok)
            except ValueError:
                raise ValueError(f"{path}: line {lineno}, column {j + 1} ({header[j]!r}): cannot read "
                                 f"{tok!r} as a number") from None
            if not np.isfinite(v):
                raise ValueError(f"{path}: line {lineno}, column {j + 1} ({header[j]!r}): {tok} is not finite")
            row.append(v)
        rows.append(row)
        linenos.append(lineno)
    if len(rows) < 4:
        raise ValueError(f"{path}: the table has {len(rows)} rows, at least 4 are needed")
    data = np.asarray(rows, float)
    _check_grid(path, header, data[:, 0], linenos)
    for q in ("normal_load", "a", "b", "penetration"):
        j = RSGEO_COLUMNS.index(q)
        bad = np.flatnonzero(data[:, j] <= 0)
        if bad.size:
            raise ValueError(f"{path}: line {linenos[bad[0]]}, column {j + 1} ({header[j]!r}): "
                             f"{q} must be > 0, got {data[bad[0], j]:.6g}")
    return header, data


def _check_grid(path, header, y, linenos):
    dy = np.diff(y)
    h = dy[0]
    for i, step in enumerate(dy):
        if step <= 0:
            raise ValueError(f"{path}: line {linenos[i + 1]}, column 1 ({header[0]!r}): y = {y[i + 1]:.10g} m "
                             f"does not increase (previous {y[i]:.10g} m)")
    bad = np.flatnonzero(np.abs(dy - h) > _STEP_RTOL * abs(h))
    if bad.size:
        i = bad[0]
        raise ValueError(f"{path}: line {linenos[i + 1]}, column 1 ({header[0]!r}): non-uniform y grid, step "
                         f"{dy[i]:.6g} m where the first step is {h:.6g} m")
