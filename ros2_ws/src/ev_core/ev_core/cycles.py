"""Drive cycles: shipped EPA schedules, the NEDC built from its UN ECE R83/R101 definition, and a
user's CSV (columns time_s, speed_mps[, grade]; the EPA files' time_seconds,
speed_meters_per_second, grade are accepted too). Every defect is reported with file and line.

Provenance of the shipped files (``ev_core/data``): US EPA dynamometer schedules (public data),
as distributed in the cycle resources of NREL's FASTSim 3.1.0 (Apache-2.0).
udds.csv sha256 ccd6754d83e2d1e0ff321051bd5cc83fdf4b4529028154bfd137d2c7b04c362c,
hwfet.csv sha256 c244d5c3942bcc404d44b643dc0359131176f6d3aaecfcd78a8d7cf391b29f13.
"""
from __future__ import annotations

import difflib
import math
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np


class CycleError(ValueError):
    """Invalid drive-cycle file or definition; the message names the file and line."""


TIME_COLUMNS = ('time_s', 'time_seconds')
SPEED_COLUMNS = ('speed_mps', 'speed_meters_per_second')
GRADE_COLUMNS = ('grade',)
BUILTIN = ('udds', 'hwfet', 'nedc')
DEFAULT_MAX_GAP_S = 60.0


@dataclass(frozen=True)
class Cycle:
    name: str
    time_s: np.ndarray
    speed_mps: np.ndarray
    grade: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        return float(np.trapezoid(self.speed_mps, self.time_s))

    def scaled(self, speed_scale: float) -> 'Cycle':
        if not (math.isfinite(speed_scale) and speed_scale > 0):
            raise CycleError(f'speed_scale must be a positive number, got {speed_scale!r}')
        return Cycle(self.name, self.time_s, self.speed_mps * speed_scale, self.grade)

    def resampled(self, dt_s: float) -> 'Cycle':
        """Linear interpolation onto t0, t0 + dt, ... (the last point kept if it falls between)."""
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise CycleError(f'control step dt must be a positive number of seconds, got {dt_s!r}')
        n = int(math.floor(self.duration_s / dt_s + 1e-9))
        t = self.time_s[0] + dt_s * np.arange(n + 1)
        return Cycle(self.name, t, np.interp(t, self.time_s, self.speed_mps),
                     np.interp(t, self.time_s, self.grade))


def _check_max_gap(max_gap_s: float | None) -> None:
    if max_gap_s is not None and not (isinstance(max_gap_s, (int, float)) and not isinstance(max_gap_s, bool)
                                      and math.isfinite(max_gap_s) and max_gap_s > 0):
        raise CycleError(f'max_gap_s must be a positive number of seconds or None, got {max_gap_s!r}')


def _strip(line: str) -> str:
    """The data part of a line: everything before '#', without surrounding blanks."""
    return line.split('#', 1)[0].strip()


def _closest(name: str, candidates) -> str | None:
    hit = difflib.get_close_matches(name, list(candidates), n=1, cutoff=0.6)
    return hit[0] if hit else None


def _columns(path: Path, lineno: int, header_line: str) -> tuple[list[str], int, int, int | None]:
    """Column names of the header and the indices of time, speed and (optional) grade."""
    header = [h.strip().lower() for h in _strip(header_line).split(',')]
    shown = _strip(header_line)
    seen: dict[str, int] = {}
    for j, h in enumerate(header):
        if h in seen and h:
            raise CycleError(f"{path}:{lineno}: column {j + 1} '{h}': duplicate column name "
                             f"(also column {seen[h] + 1})")
        seen[h] = j
    known = TIME_COLUMNS + SPEED_COLUMNS + GRADE_COLUMNS
    unknown = [(j, h) for j, h in enumerate(header) if h not in known]

    def col(names, required):
        for n in names:
            if n in header:
                return header.index(n)
        # a close miss among the unknown columns is a misspelling, not an extra column
        for j, h in unknown:
            guess = _closest(h, names)
            if guess is not None and required:
                raise CycleError(f"{path}:{lineno}: missing column '{names[0]}' (header is {shown!r}; "
                                 f"column {j + 1} '{h}': did you mean '{guess}'?)")
            if guess is not None:
                raise CycleError(f"{path}:{lineno}: column {j + 1} '{h}': unknown column; did you mean "
                                 f"'{guess}'? (header is {shown!r})")
        if required:
            raise CycleError(f"{path}:{lineno}: missing column '{names[0]}' (header is {shown!r}; "
                             f"expected time_s,speed_mps[,grade])")
        return None

    return header, col(TIME_COLUMNS, True), col(SPEED_COLUMNS, True), col(GRADE_COLUMNS, False)


def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise CycleError(f'{path}: cycle file not found') from None
    except IsADirectoryError:
        raise CycleError(f'{path}: is a directory, not a cycle file') from None
    except OSError as exc:
        raise CycleError(f'{path}: cannot read cycle file: {exc.strerror or exc}') from None
    try:
        text = raw.decode('utf-8-sig')
    except UnicodeDecodeError as exc:
        lineno = raw.count(b'\n', 0, exc.start) + 1      # the 1-based line of the offending byte
        raise CycleError(f'{path}:{lineno}: not a UTF-8 text file '
                         f'(byte {exc.start})') from None
    return text.replace('\r\n', '\n').replace('\r', '\n')   # universal newlines, as open() reads


def _header(path: Path, text: str) -> tuple[int, str, int]:
    """(1-based line of the header, the header line, offset of the first body character)."""
    pos, lineno = 0, 1
    while pos < len(text):
        end = text.find('\n', pos)
        end = len(text) if end < 0 else end
        line = text[pos:end]
        if _strip(line):
            return lineno, line, end + 1
        pos, lineno = end + 1, lineno + 1
    raise CycleError(f'{path}: empty cycle file (expected a header: time_s,speed_mps[,grade])')


def _data_lines(body: str, first: int) -> list[tuple[int, str]]:
    """(1-based line, text) of every data line of the body; ``first`` is the header's line."""
    return [(i, ln) for i, ln in enumerate(body.split('\n'), start=first + 1) if _strip(ln)]


def _scan(path: Path, rows: list[tuple[int, str]], header: list[str]) -> np.ndarray:
    """Line-exact parse: the first bad line and cell raise; otherwise the data as floats."""
    ncol = len(header)
    out = np.empty((len(rows), ncol))
    for r, (lineno, ln) in enumerate(rows):
        cells = _strip(ln).split(',')
        if len(cells) != ncol:
            raise CycleError(f'{path}:{lineno}: expected {ncol} cells, found {len(cells)}')
        for j, (name, cell) in enumerate(zip(header, cells)):
            try:
                out[r, j] = float(cell)
            except ValueError:
                raise CycleError(f"{path}:{lineno}: column '{name}': not a number: {cell.strip()!r}") from None
    return out


def _fast(path: Path) -> tuple[int, str, np.ndarray] | None:
    """numpy's C reader (np.loadtxt: about 0.25 s and the array's memory per 1e6 rows) straight
    from the file; it skips empty lines and '#' comments like the line-exact scan. None if it
    refuses anything: the scan then finds and names the line."""
    try:
        with open(path, encoding='utf-8-sig', newline=None) as f:     # universal newlines
            lineno = 0
            for line in iter(f.readline, ''):
                lineno += 1
                if _strip(line):
                    break
            else:
                return None
            with warnings.catch_warnings():
                warnings.simplefilter('ignore')
                data = np.loadtxt(f, delimiter=',', comments='#', dtype=float, ndmin=2)
        return lineno, line.rstrip('\n'), data
    except Exception:                  # noqa: BLE001 - any refusal: the exact scan names the line
        return None


def _parse_csv(path: Path, max_gap_s: float | None) -> Cycle:
    _check_max_gap(max_gap_s)
    fast = _fast(path)
    if fast is not None:
        first, header_line, data = fast
        header, it, iv, ig = _columns(path, first, header_line)
    if fast is None or data.shape[1] != len(header):
        text = _read_text(path)
        first, header_line, start = _header(path, text)
        header, it, iv, ig = _columns(path, first, header_line)
        data = _scan(path, _data_lines(text[start:], first), header)
    if len(data) < 2:
        raise CycleError(f'{path}:{first}: needs at least two data rows after the header, found {len(data)}')

    def line(k: int) -> int:
        """1-based line of data row k (the file is read again: only on an error)."""
        text = _read_text(path)
        _, _, start = _header(path, text)
        return _data_lines(text[start:], first)[k][0]

    with np.errstate(over='ignore', invalid='ignore'):     # inf differences of huge times are checked
        return _checked(path, data, header, it, iv, ig, max_gap_s, line)


def _checked(path, data, header, it, iv, ig, max_gap_s, line) -> Cycle:
    t, v = data[:, it], data[:, iv]
    g = data[:, ig] if ig is not None else np.zeros_like(t)
    for name, arr in ((header[it], t), (header[iv], v), ('grade', g)):
        bad = ~np.isfinite(arr)
        if bad.any():
            k = int(np.argmax(bad))
            raise CycleError(f"{path}:{line(k)}: column '{name}': value must be finite, got {float(arr[k])!r}")
    if (v < 0).any():
        k = int(np.argmax(v < 0))
        raise CycleError(f"{path}:{line(k)}: column '{header[iv]}': speed must be >= 0, got {float(v[k])!r}")
    dtv = np.diff(t)
    if (dtv <= 0).any():
        k = int(np.argmax(dtv <= 0)) + 1
        raise CycleError(f"{path}:{line(k)}: column '{header[it]}': time must increase strictly "
                         f"({float(t[k - 1])!r} then {float(t[k])!r})")
    if max_gap_s is not None and (dtv > max_gap_s).any():
        k = int(np.argmax(dtv > max_gap_s)) + 1
        raise CycleError(f"{path}:{line(k)}: column '{header[it]}': gap of {dtv[k - 1]:g} s "
                         f"exceeds the limit of {max_gap_s:g} s")
    t_rel = t - t[0]
    if not np.isfinite(t_rel[-1]):
        raise CycleError(f"{path}:{line(len(t) - 1)}: column '{header[it]}': time span from "
                         f"{float(t[0])!r} to {float(t[-1])!r} is too large")
    if (np.diff(t_rel) <= 0).any():    # distinct times that collapse when counted from the start
        k = int(np.argmax(np.diff(t_rel) <= 0)) + 1
        raise CycleError(f"{path}:{line(k)}: column '{header[it]}': time step too small for the magnitude "
                         f"of the times ({float(t[k - 1])!r} then {float(t[k])!r})")
    return Cycle(path.stem, t_rel, v, g)


def nedc() -> Cycle:
    """NEDC (UN ECE R83/R101): four ECE-15 urban cycles then one EUDC, 1180 s, 1 Hz.

    Each segment is (duration_s, speed at its end in km/h); speeds vary linearly in a segment.
    """
    ece = [(11, 0), (4, 15), (8, 15), (2, 10), (3, 0), (21, 0), (5, 15), (2, 15),   # first part
           (5, 32), (24, 32), (8, 10), (3, 0), (21, 0), (5, 15), (2, 15), (9, 35),
           (2, 35), (8, 50), (12, 50), (8, 35), (13, 35), (9, 10), (3, 0), (7, 0)]
    # ECE-15 as in R83 Annex 4a: 195 s with gear-shift pauses; the listed pieces sum to 195 s.
    eudc = [(20, 0), (5, 15), (2, 15), (9, 35), (2, 35), (8, 50), (2, 50), (13, 70), (50, 70),
            (8, 50), (69, 50), (13, 70), (50, 70), (35, 100), (30, 100), (20, 120), (10, 120),
            (16, 80), (8, 50), (10, 0), (20, 0)]
    segs = ece * 4 + eudc
    t, v = [0.0], [0.0]
    for dur, vend in segs:
        t.append(t[-1] + dur)
        v.append(vend / 3.6)
    tt = np.arange(0.0, t[-1] + 0.5, 1.0)
    return Cycle('nedc', tt, np.interp(tt, t, v), np.zeros_like(tt))


def load_cycle(name_or_path: str | Path, *, max_gap_s: float | None = DEFAULT_MAX_GAP_S) -> Cycle:
    """'udds', 'hwfet', 'nedc', or a path to a CSV file."""
    text = str(name_or_path)
    if text.lower() == 'nedc':
        return nedc()
    if text.lower() in BUILTIN:
        path = Path(str(resources.files('ev_core') / 'data' / f'{text.lower()}.csv'))
        cyc = _parse_csv(path, max_gap_s)
        return Cycle(text.lower(), cyc.time_s, cyc.speed_mps, cyc.grade)
    path = Path(text)
    if not path.suffix and '/' not in text:
        guess = _closest(text.lower(), BUILTIN)
        hint = f"; did you mean '{guess}'?" if guess else ''
        raise CycleError(f"unknown cycle '{text}' (built-in: {', '.join(BUILTIN)}; or a path to a CSV file{hint})")
    return _parse_csv(path, max_gap_s)
