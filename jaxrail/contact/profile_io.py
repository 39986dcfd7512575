"""Reading and writing wheel/rail profile files (`load_profile`, `save_profile_csv`).

Every loader returns a `Profile` in jaxrail's local profile coordinates
(see `jaxrail.contact.profile`): SI metres, ``y`` toward the field side, ``z``
positive **up** (wheel: ``z = r_nominal - r``), points sorted to increasing
``y``.  Supported formats:

``"simpack"`` (``.prw`` wheel, ``.prr`` rail)
    SIMPACK ASCII rail/wheel profile as distributed with the Manchester Contact
    Benchmark (CONTACT ``examples/MBench_*_v3.pr?``).  ``!`` starts a comment
    (so a commented-out point is skipped), ``header.begin … header.end`` gives
    ``type`` (0 rail, 1 wheel), ``spline.begin … spline.end`` the processing
    options, applied in SIMPACK's numbered order: ``shift.y/z``, ``rotate``
    (about x, counter-clockwise in the file's (y, z) plane — an assumption,
    the MBench files use 0), ``bound.*`` (clipping only when min < max),
    ``mirror.y/z``, ``inversion`` (order only), ``units.len.f`` (file length
    units per metre).  After these options the points are in CONTACT's
    canonical form — y toward the field side, **z down** — so jaxrail takes
    ``z = -z_file`` (``data/README.md``, "Mapping to jaxrail axes").
``"en15302"`` (``.dat``)
    Two columns y, z in mm, whitespace (tabs and/or spaces) separated, no
    header, as the EN 15302 Annex D files (A_WRCC).  Wheels: z up, tape-circle
    origin; rail: z up, gauge side at negative y.  Taken as they are.
``"csv"`` (``.csv``)
    Comma-separated y, z in mm, z up (jaxrail's convention), y toward the
    field side; an optional non-numeric header line and ``#`` comments.
    ``kind`` is required.

Rails may already contain their inclination: ``cant_included`` is taken from
the argument if given, else 1/40 for a SIMPACK rail whose comment says
"already canted" together with "1:40" or "Manchester"/"MBench" (the MBench
UIC60), else 1/20 for the EN 15302 rail ``SUIC519A`` (inclination derived from
its arcs, ``data/README.md``), else 0.
"""

from __future__ import annotations

import math
import os
import re
from importlib import resources
from pathlib import Path

import numpy as np

from jaxrail.contact.profile import MIN_POINTS, Profile

_FORMATS = ("simpack", "en15302", "csv")
_EXT_FORMAT = {".prw": "simpack", ".prr": "simpack", ".dat": "en15302", ".txt": "en15302", ".csv": "csv"}
_EXT_KIND = {".prw": "wheel", ".prr": "rail"}

#: y spacing [m] at or below which consecutive points are merged (duplicates; the MBench rail
#: has points 1e-6 mm apart on its near-vertical flanks, which are kept).
MERGE_TOL = 1e-12


def _fail(path, msg):
    raise ValueError(f"{path}: {msg}")


def _parse_simpack(path: Path, text: str) -> tuple[np.ndarray, np.ndarray, dict, dict]:
    header: dict[str, str] = {}
    options: dict[str, str] = {}
    points: list[tuple[float, float]] = []
    lines: list[int] = []
    section = None
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("!", 1)[0].strip()
        if not line:
            continue
        low = line.lower()
        if low in ("header.begin", "spline.begin", "point.begin"):
            section = low.split(".")[0]
            continue
        if low in ("header.end", "spline.end", "point.end"):
            section = None
            continue
        if section in ("header", "spline"):
            if "=" not in line:
                _fail(path, f"line {lineno}: expected 'key = value' in {section} block, got {raw.strip()!r}")
            key, val = (s.strip() for s in line.split("=", 1))
            (header if section == "header" else options)[key.lower()] = val.strip("'\"")
        elif section == "point":
            parts = line.replace(",", " ").split()
            if len(parts) not in (2, 3):
                _fail(path, f"line {lineno}: expected 'y z [weight]' in point block, got {raw.strip()!r}")
            try:
                points.append((float(parts[0]), float(parts[1])))
            except ValueError:
                _fail(path, f"line {lineno}: non-numeric point {raw.strip()!r}")
            lines.append(lineno)
    # the comment option contains '!'-free text inside quotes; recover it from the raw text
    m = re.search(r"^\s*comment\s*=\s*'([^']*)'", text, flags=re.MULTILINE | re.IGNORECASE)
    if m:
        options["comment"] = m.group(1)
    if not points:
        _fail(path, "no 'point.begin … point.end' block with points (is this a SIMPACK .prw/.prr file?)")
    pts = np.asarray(points, dtype=float)
    header["_lines"] = np.asarray(lines, dtype=int)
    return pts[:, 0], pts[:, 1], header, options


def _opt(options, key, default, path):
    if key not in options:
        return default
    try:
        return float(options[key])
    except ValueError:
        _fail(path, f"option {key} = {options[key]!r} is not a number")


def _apply_simpack_options(y, z, options, path, lines=None, units_f=None):
    """SIMPACK processing options in their numbered order; returns (y, z) in metres, z down
    (and the file line of every kept point)."""
    lines = np.arange(1, y.size + 1) if lines is None else lines
    y = y + _opt(options, "shift.y", 0.0, path)
    z = z + _opt(options, "shift.z", 0.0, path)
    ang = _opt(options, "rotate", 0.0, path) / _opt(options, "units.ang.f", 1.0, path)
    if ang != 0.0:
        c, s = math.cos(ang), math.sin(ang)
        y, z = c * y - s * z, s * y + c * z
    ymin, ymax = _opt(options, "bound.y.min", 1.0, path), _opt(options, "bound.y.max", 0.0, path)
    zmin, zmax = _opt(options, "bound.z.min", 1.0, path), _opt(options, "bound.z.max", 0.0, path)
    keep = np.ones(y.shape, bool)
    if ymin < ymax:
        keep &= (y >= ymin) & (y <= ymax)
    if zmin < zmax:
        keep &= (z >= zmin) & (z <= zmax)
    y, z, lines = y[keep], z[keep], lines[keep]
    if int(_opt(options, "mirror.y", 0, path)):
        y = -y
    if int(_opt(options, "mirror.z", 0, path)):
        z = -z
    if int(_opt(options, "inversion", 0, path)):
        y, z, lines = y[::-1], z[::-1], lines[::-1]
    f = _opt(options, "units.len.f", 1000.0, path) if units_f is None else units_f
    if not f > 0:
        _fail(path, f"units.len.f must be positive, got {f}")
    return y / f, z / f, lines


def _read_columns(path: Path, text: str, sep: str | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = []
    lines = []
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        parts = [p for p in (line.split(sep) if sep else line.split()) if p.strip() != ""]
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            if not rows and sep == ",":
                continue  # header line
            _fail(path, f"line {lineno}: non-numeric value in {raw.strip()!r}")
        if len(vals) < 2:
            _fail(path, f"line {lineno}: expected two columns y, z, got {raw.strip()!r}")
        rows.append(vals[:2])
        lines.append(lineno)
    if not rows:
        _fail(path, "no data rows")
    a = np.asarray(rows, dtype=float)
    return a[:, 0], a[:, 1], np.asarray(lines, dtype=int)


def _check_order(y, lines, path):
    """Points must run monotonically in y (either way): a reversal is a folded profile
    (not single-valued in y), an equal y a duplicate point; both name the file line."""
    d = np.diff(y)
    for i in np.nonzero(np.abs(d) <= MERGE_TOL)[0]:
        _fail(path, f"line {lines[i + 1]}: duplicate point, y = {y[i + 1] * 1e3:.6g} mm equals the y of line "
                    f"{lines[i]}; remove one of them")
    if d.size and np.any(np.sign(d) != np.sign(d[0])):
        i = int(np.nonzero(np.sign(d) != np.sign(d[0]))[0][0])
        _fail(path, f"line {lines[i + 1]}: the profile folds back (y runs "
                    f"{'up' if d[0] > 0 else 'down'} until line {lines[i]}, then turns at y = {y[i] * 1e3:.6g} mm); "
                    f"a profile must be single-valued in y")


#: plausible extent of a profile in metres (width in y, height in z): outside it the length
#: units of the file are almost certainly wrong.
_WIDTH_RANGE = (0.01, 0.5)
_HEIGHT_MAX = 0.3


def _check_units(y, z, kind, path, units):
    width, height = float(np.ptp(y)), float(np.ptp(z))
    if not (_WIDTH_RANGE[0] <= width <= _WIDTH_RANGE[1]) or height > _HEIGHT_MAX:
        _fail(path, f"read as {units}, the {kind} profile is {width * 1e3:.4g} mm wide and {height * 1e3:.4g} mm "
                    f"high (a wheel or rail is 10-500 mm wide); the file's length units look wrong: pass "
                    f"units='m' or units='mm' to load_profile")


def _sorted_unique(y, z, path):
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(z))):
        _fail(path, "non-finite coordinates")
    order = np.argsort(y, kind="stable")
    y, z = y[order], z[order]
    keep = np.concatenate([[True], np.diff(y) > MERGE_TOL])
    if np.any(np.diff(y)[~keep[1:]] < 0):  # pragma: no cover - argsort guarantees order
        _fail(path, "y not sortable")
    y, z = y[keep], z[keep]
    if y.size < MIN_POINTS:
        _fail(path, f"needs at least {MIN_POINTS} distinct points, found {y.size}")
    return y, z


def _default_rail_cant(fmt, path: Path, comment: str) -> float:
    c = comment.lower()
    if fmt == "simpack" and "already canted" in c:
        if "1:20" in c:
            return 1.0 / 20.0
        if "1:40" in c or "manchester" in c or "mbench" in c:
            return 1.0 / 40.0
        _fail(path, "rail is 'already canted' but the inclination is not stated; pass cant_included=")
    if fmt == "en15302" and path.stem.upper().startswith("SUIC519A"):
        return 1.0 / 20.0
    return 0.0


def load_profile(path: str | os.PathLike, kind: str | None = None, format: str | None = None,
                 name: str | None = None, cant_included: float | None = None,
                 units: str | None = None) -> Profile:
    """Read a wheel or rail profile file into a `Profile` (SI metres, z up, y toward the field side).

    Args:
        path: the file.
        kind: ``"wheel"`` or ``"rail"``; inferred from the extension (``.prw``
            wheel, ``.prr`` rail) or the SIMPACK header ``type``; required for
            ``.dat`` and ``.csv`` files.
        format: ``"simpack"``, ``"en15302"`` or ``"csv"``; inferred from the
            extension (``.prw/.prr``, ``.dat/.txt``, ``.csv``) if omitted.
        name: label; defaults to the file stem.
        cant_included: inclination already in the rail data (e.g. 1/40); default
            as described in the module docstring.  Must be 0 for wheels.
        units: length unit of the file, ``"mm"`` or ``"m"``; default: mm for ``.dat``
            and ``.csv``, ``units.len.f`` for SIMPACK files.  The loaded profile must be
            10-500 mm wide and at most 300 mm high, else ``ValueError`` suggesting it.

    Raises:
        ValueError: unknown format or kind, kind contradicting the file header, a
            SIMPACK header ``type`` contradicting the extension (pass ``kind=``), missing
            kind, malformed lines, too few points, non-finite values, a folded profile
            or a duplicate y (naming the line), implausible units.
        FileNotFoundError: the file does not exist.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"profile file not found: {path}")
    ext = path.suffix.lower()
    if format is None:
        if ext not in _EXT_FORMAT:
            _fail(path, f"cannot infer the format from extension {ext!r}; pass format= one of {_FORMATS}")
        format = _EXT_FORMAT[ext]
    format = format.lower()
    if format not in _FORMATS:
        _fail(path, f"unknown format {format!r}; expected one of {_FORMATS}")
    if kind is not None and kind not in ("wheel", "rail"):
        _fail(path, f"kind must be 'wheel' or 'rail', got {kind!r}")
    if units is not None and units not in ("mm", "m"):
        _fail(path, f"units must be 'mm' or 'm', got {units!r}")
    text = path.read_text(encoding="utf-8", errors="replace")
    comment = ""
    if format == "simpack":
        y, z, header, options = _parse_simpack(path, text)
        comment = options.get("comment", "")
        file_kind = None
        if "type" in header:
            t = header["type"].strip()
            if t not in ("0", "1"):
                _fail(path, f"header type must be 0 (rail) or 1 (wheel), got {t!r}")
            file_kind = "wheel" if t == "1" else "rail"
        ext_kind = _EXT_KIND.get(ext)
        if kind is None and file_kind is not None and ext_kind is not None and file_kind != ext_kind:
            _fail(path, f"header type = {header['type'].strip()} says {file_kind!r} but the extension {ext} says "
                        f"{ext_kind!r}; pass kind='wheel' or kind='rail'")
        stated = {k for k in (file_kind, ext_kind) if k is not None}
        if kind is None:
            kind = file_kind or ext_kind
        elif stated and kind not in stated:
            _fail(path, f"kind={kind!r} contradicts the file (header/extension says {(file_kind or ext_kind)!r})")
        y, z, lines = _apply_simpack_options(y, z, options, path, header["_lines"],
                                             None if units is None else (1000.0 if units == "mm" else 1.0))
        z = -z  # SIMPACK/CONTACT canonical z is down; jaxrail z is up
        units = units or f"units.len.f = {_opt(options, 'units.len.f', 1000.0, path):g} per m"
    else:
        y, z, lines = _read_columns(path, text, "," if format == "csv" else None)
        scale = 1.0 if units == "m" else 1e-3
        y, z = y * scale, z * scale
        units = units or "mm"
    if kind is None:
        _fail(path, f"cannot infer kind (wheel/rail) for a {format} file; pass kind='wheel' or kind='rail'")
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(z))):
        _fail(path, "non-finite coordinates")
    if y.size < MIN_POINTS:
        _fail(path, f"needs at least {MIN_POINTS} distinct points, found {y.size}")
    _check_order(y, lines, path)
    _check_units(y, z, kind, path, units)
    y, z = _sorted_unique(y, z, path)
    if cant_included is None:
        cant_included = _default_rail_cant(format, path, comment) if kind == "rail" else 0.0
    elif kind == "wheel" and cant_included != 0:
        _fail(path, "cant_included applies to rails only")
    return Profile(y, z, kind=kind, name=name or path.stem, cant_included=cant_included)


def save_profile_csv(profile: Profile, path: str | os.PathLike, header: bool = True) -> Path:
    """Write a (single, unbatched) profile as CSV: y, z in mm, z up; readable by `load_profile`.

    The header line records kind, name and cant_included as a ``#`` comment
    plus the column names.
    """
    y, z = profile.to_mm()
    if y.ndim != 1:
        raise ValueError(f"save_profile_csv needs an unbatched profile, got y of shape {y.shape}")
    path = Path(path)
    lines = []
    if header:
        lines.append(f"# jaxrail profile kind={profile.kind} name={profile.name} "
                     f"cant_included={profile.cant_included!r}")
        lines.append("y_mm,z_mm")
    lines += [f"{a:.17g},{b:.17g}" for a, b in zip(y, z)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# ----------------------------------------------------------------- package data
def _load_packaged(filename: str, name: str) -> Profile:
    ref = resources.files("jaxrail").joinpath("data", "profiles", filename)
    with resources.as_file(ref) as p:
        return load_profile(p, name=name)


def mbench_s1002() -> Profile:
    """The Manchester Contact Benchmark S1002 wheel (CONTACT ``MBench_S1002_v3.prw``, Apache-2.0).

    399 points, y = -69.61 … 60 mm (the flange-back point is commented out in
    the file), z up, tape-circle origin.
    """
    return _load_packaged("MBench_S1002_v3.prw", "MBench S1002")


def mbench_uic60() -> Profile:
    """The Manchester Contact Benchmark UIC60 rail, **canted 1:40 in the data** (``cant_included=1/40``).

    Origin at the highest point of the canted profile, gauge side at negative y,
    z up (CONTACT ``MBench_UIC60_v3.prr``, Apache-2.0).
    """
    return _load_packaged("MBench_UIC60_v3.prr", "MBench UIC60 (1:40)")
