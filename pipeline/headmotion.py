"""Head-motion removal (seed 3.1; docs/HEADMOTION.md): a head-fixed frame from the two references.

Per sample, the 2D rigid transform that puts the upper-incisor reference at the origin and the
nose-root -> upper-incisor direction at the reference angle is applied to every coil. Two points
fix a 2D rigid transform exactly, so no fitting is needed. Everything is vectorised over
samples; loops run only over coils and over runs of valid samples.

Order of work (docs/HEADMOTION.md):
1. invalid samples become NaN; the rigidity check (nose-incisor distance against its median)
   masks samples beyond the tolerance and removes them from the references;
2. NaN gaps up to ``max_gap_s`` are filled by pchip, longer ones stay NaN (and are reported);
3. the references are low-passed (default 5 Hz), the transform applied, then every other coil
   is low-passed (default 20 Hz); zero-phase Butterworth, each run of finite samples on its
   own. The references come out as their filtered selves (incisor at the origin).

Angles in degrees in the public API (radians inside), positions in mm.
"""

from __future__ import annotations

import functools
import json
import warnings

import numpy as np

from pipeline.errors import DataError
from pipeline.sweep import PLATE_ROLES, finite_xy

PER_SWEEP = "per_sweep_mean"
#: the session's angle without rest or bite-plate trials: median of the sweeps' mean angles
SESSION_MEDIAN = "session_median"
#: session ``reference.method`` values
REFERENCE_METHODS = ("two_point", "rigid_3d", "none")


def options_with_defaults(opts: dict | None) -> dict:
    """The ``headmotion`` options with the config schema's defaults filled in (the schema is
    their one source: schemas/config.schema.yaml)."""
    if not opts:  # the usual call: the defaults, validated once per process
        flat = _default_options()
        # scalars only (the schema's types): a shallow copy is a copy of its own
        return dict(flat) if flat is not None else json.loads(_default_options_json())
    from pipeline.config import section_options

    return section_options("headmotion", opts, "headmotion options")


@functools.lru_cache(maxsize=1)
def _default_options() -> dict | None:
    """The defaults when every value is a scalar (else None)."""
    d = json.loads(_default_options_json())
    return d if all(isinstance(v, (str, int, float, bool)) or v is None
                    for v in d.values()) else None


@functools.lru_cache(maxsize=1)
def _default_options_json() -> str:
    from pipeline.config import section_options

    return json.dumps(section_options("headmotion", None, "headmotion options"))


# ---------------------------------------------------------------------------------------------
# runs, gaps, filters


def nan_runs(missing: np.ndarray) -> np.ndarray:
    """(k, 2) start/stop (exclusive) indices of the True runs of a 1-D bool array."""
    m = np.concatenate([[False], np.asarray(missing, bool), [False]])
    d = np.diff(m.astype(np.int8))
    return np.column_stack([np.flatnonzero(d == 1), np.flatnonzero(d == -1)])


def fill_gaps(pos_mm: np.ndarray, fs_hz: float, max_gap_s: float, context: int = 8):
    """Fill interior NaN gaps of at most ``max_gap_s`` by pchip, per coil.

    pos_mm: (n, coils, 2); a sample is missing when either axis is NaN. The interpolant of a
    gap goes through up to ``context`` valid samples on each side (pchip is local: farther
    samples would not change it). Gaps touching the start or end of the sweep cannot be
    interpolated and stay. Returns ``(filled, report)``, report:
    ``{"filled": [(coil, start, stop)], "left": [(coil, start, stop)]}`` in samples.
    """
    return _fill_gaps(np.array(pos_mm, dtype=float, copy=True), fs_hz, max_gap_s, context)


def _fill_gaps(out: np.ndarray, fs_hz: float, max_gap_s: float, context: int = 8):
    """:func:`fill_gaps` in place on ``out``, a float array of the caller's own."""
    n = out.shape[0]
    max_n = int(np.floor(max_gap_s * fs_hz + 1e-9))
    filled, left = [], []
    missing_all = ~finite_xy(out)
    if not missing_all.any():
        return out, {"filled": filled, "left": left}
    coils = np.flatnonzero(missing_all.any(axis=0))
    for c in coils:
        miss = missing_all[:, c]
        out[miss, c, :] = np.nan
        for a, b in nan_runs(miss).tolist():
            if a == 0 or b == n or b - a > max_n:
                left.append((int(c), a, b))
                continue
            lo, hi = max(0, a - context), min(n, b + context)
            at = np.flatnonzero(~miss[lo:hi]) + lo  # the valid samples around the gap
            if at.size < 2:
                left.append((int(c), a, b))
                continue
            xs = at.tolist()
            q = np.arange(a, b, dtype=float)
            for axis in (0, 1):
                out[a:b, c, axis] = _pchip_inside(xs, out[at, c, axis].tolist(),
                                                  xs.index(a - 1), q)
            filled.append((int(c), a, b))
    return out, {"filled": filled, "left": left}


def _sign(v: float) -> float:
    return (v > 0) - (v < 0)


def _pchip_slope(h, m, j: int) -> float:
    """The pchip derivative at knot j from the knot spacings ``h`` and secant slopes ``m``
    (Fritsch-Carlson: zero at a local extremum, else the weighted harmonic mean; the
    one-sided three-point estimate at the ends), the arithmetic of SciPy's
    PchipInterpolator operation for operation."""
    if len(m) == 1:  # two knots: the line through them
        return m[0]
    if j == 0 or j == len(m):
        h0, h1, m0, m1 = (h[0], h[1], m[0], m[1]) if j == 0 else (h[-1], h[-2], m[-1], m[-2])
        d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
        if _sign(d) != _sign(m0):
            return 0.0
        if _sign(m0) != _sign(m1) and abs(d) > 3.0 * abs(m0):
            return 3.0 * m0
        return d
    if _sign(m[j]) != _sign(m[j - 1]) or m[j] == 0 or m[j - 1] == 0:
        return 0.0
    w1 = 2 * h[j] + h[j - 1]
    w2 = h[j] + 2 * h[j - 1]
    return 1.0 / ((w1 / m[j - 1] + w2 / m[j]) / (w1 + w2))


def _pchip_inside(xs: list, ys: list, i: int, q: np.ndarray) -> np.ndarray:
    """Piecewise cubic Hermite (pchip) interpolant through knots ``xs``, ``ys`` at the points
    ``q``, which all lie between knots i and i + 1 (a gap between two valid samples). As
    SciPy's PchipInterpolator evaluates it (same coefficients, same order of operations), at
    a fraction of its set-up cost for one interval."""
    h = [x1 - x0 for x0, x1 in zip(xs[:-1], xs[1:])]
    m = [(y1 - y0) / hk for y0, y1, hk in zip(ys[:-1], ys[1:], h)]
    d0, d1 = _pchip_slope(h, m, i), _pchip_slope(h, m, i + 1)
    dx, slope = h[i], m[i]
    t = (d0 + d1 - 2 * slope) / dx
    c0, c1, c2, c3 = t / dx, (slope - d0) / dx - t, d0, ys[i]
    s = q - xs[i]
    s2 = s * s
    return c3 + c2 * s + c1 * s2 + c0 * (s2 * s)


@functools.lru_cache(maxsize=32)
def butter_sos(order: int, cutoff_hz: float, fs_hz: float):
    """Butterworth low-pass sections and their step-response initial state (cached:
    designing costs more than filtering a sweep)."""
    from scipy.signal import butter, sosfilt_zi

    sos = butter(order, cutoff_hz, btype="low", fs=fs_hz, output="sos")
    return sos, sosfilt_zi(sos)


@functools.lru_cache(maxsize=64)
def _end_weights(m: int) -> np.ndarray:
    """Weights w (m,) such that w @ x[:m] is the value at row 0 of the least-squares line
    through the first m rows."""
    t = np.arange(m, dtype=float)
    tc = t - t.mean()
    return 1.0 / m - t.mean() * tc / (tc @ tc)


def _end_value(x: np.ndarray, m: int) -> np.ndarray:
    """Value at the first row of a straight line fitted to the first ``m`` rows of x (n, k):
    a pivot for the odd extension that does not inherit the first sample's noise."""
    m = min(m, x.shape[0])
    if m < 3:
        return x[0]
    return _end_weights(m) @ x[:m]


def filtfilt_sos(sos, zi, x: np.ndarray, padlen: int, pivot_n: int = 1) -> np.ndarray:
    """Forward-backward filtering along axis 0 with odd extension, as scipy's sosfiltfilt but
    with the initial state precomputed and the extension pivoting on a line fitted to the
    first/last ``pivot_n`` samples (edge values less noisy). x: (n, k) finite."""
    n = x.shape[0]
    padlen = min(padlen, n - 1)
    a = b = None
    if padlen > 0:
        a, b = _end_value(x, pivot_n), _end_value(x[::-1], pivot_n)
    return _filtfilt_rows(sos, zi, x.T, padlen, a, b).T  # (samples, columns)


def _filtfilt_rows(sos, zi, xt: np.ndarray, padlen: int, a, b) -> np.ndarray:
    """:func:`filtfilt_sos` of ``xt.T`` in the layout the filter runs in: xt (k, n), the odd
    extension's pivots a, b (k,) at the start and end (padlen > 0); (k, n) out."""
    k, n = xt.shape
    # built (columns, samples) C-ordered: no moving of axes and no copies between the passes
    # beyond the reversal
    y = np.empty((k, n + 2 * max(padlen, 0)))
    if padlen > 0:
        y[:, :padlen] = 2 * a[:, None] - xt[:, padlen:0:-1]
        y[:, padlen:padlen + n] = xt
        y[:, padlen + n:] = 2 * b[:, None] - xt[:, -2:-padlen - 2:-1]
    else:
        y[:] = xt
    _sosfilt_rows(sos, y, zi[None, :, :] * y[:, None, :1])
    y = y[:, ::-1].copy()
    _sosfilt_rows(sos, y, zi[None, :, :] * y[:, None, :1])
    y = y[:, ::-1]
    return y[:, padlen:padlen + n] if padlen > 0 else y


#: scipy.signal.sosfilt's compiled cascade, called directly (its checks, axis moves and copies
#: cost more than filtering a sweep's few thousand samples, four times a sweep); None: the
#: public function. Private to SciPy, so it is used only after it gave sosfilt's numbers on a
#: probe (:func:`_checked_kernel`, first use in a process).
_sos_kernel = "unchecked"


def _checked_kernel():
    """SciPy's compiled cascade when it exists and filters a probe bit for bit as the public
    ``sosfilt`` does (rows in place, (rows, sections, 2) state); else None."""
    try:
        from scipy.signal import butter, sosfilt, sosfilt_zi
        from scipy.signal._sosfilt import _sosfilt

        sos = butter(4, 0.1, output="sos")
        x = np.cos(np.arange(3 * 50).reshape(3, 50) * 0.3)
        zi = sosfilt_zi(sos)[None, :, :] * x[:, None, :1]
        want, _ = sosfilt(sos, x, axis=-1, zi=zi.transpose(1, 0, 2))
        got = x.copy()
        _sosfilt(sos, got, zi.copy())
        return _sosfilt if np.array_equal(got, want) else None
    except Exception:  # moved, renamed or changed: the public function
        return None


def _sosfilt_rows(sos, y: np.ndarray, zi: np.ndarray) -> None:
    """Filter every row of ``y`` (k, m), C-ordered float64, in place with the cascade ``sos``
    from the initial state ``zi`` (k, sections, 2), which it overwrites."""
    global _sos_kernel
    if isinstance(_sos_kernel, str):
        _sos_kernel = _checked_kernel()
    if _sos_kernel is not None:
        _sos_kernel(sos, y, zi)
        return
    from scipy.signal import sosfilt

    y[...], _ = sosfilt(sos, y, axis=-1, zi=zi.transpose(1, 0, 2))


def lowpass(x: np.ndarray, fs_hz: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (forward-backward, odd padding), NaN-aware.

    x: (n, ...) with NaN where missing. Each run of finite samples is filtered on its own (a
    gap never smears into its neighbours); columns sharing a missing pattern are filtered in
    one call. A cut-off at or above Nyquist returns the input unchanged.
    """
    x = np.asarray(x, dtype=float)
    if cutoff_hz >= 0.5 * fs_hz or x.shape[0] < 2:
        return x.copy()
    sos, zi, pad, piv = _lowpass_design(order, cutoff_hz, fs_hz)
    flat = x.reshape(x.shape[0], -1)
    fin = np.isfinite(flat)
    if fin.all():
        return filtfilt_sos(sos, zi, flat, pad, piv).reshape(x.shape)
    out = np.full_like(flat, np.nan)
    groups: dict[bytes, list[int]] = {}
    for j in range(flat.shape[1]):
        groups.setdefault(np.packbits(fin[:, j]).tobytes(), []).append(j)
    for cols in groups.values():
        for a, b in nan_runs(fin[:, cols[0]]):  # runs of finite samples
            seg = flat[a:b][:, cols]
            out[a:b, cols] = seg if b - a < 2 else filtfilt_sos(sos, zi, seg, pad, piv)
    return out.reshape(x.shape)


def _lowpass_design(order, cutoff_hz, fs_hz):
    """The sections, their initial state, the padding and the pivot length of :func:`lowpass`."""
    sos, zi = butter_sos(int(order), float(cutoff_hz), float(fs_hz))
    # pad over two periods of the cut-off (scipy's default of 15 samples is short for a 5 Hz
    # filter at 200 Hz), pivot on a line over half a period
    pad = max(3 * (2 * len(sos) + 1), int(round(2 * fs_hz / cutoff_hz)))
    piv = max(1, int(round(0.5 * fs_hz / cutoff_hz)))
    return sos, zi, pad, piv


def _lowpass_rows(xt: np.ndarray, fs_hz: float, cutoff_hz: float, order: int = 4):
    """:func:`lowpass` of ``xt.T`` for xt (columns, samples) C-ordered, in that layout, the
    same numbers; None when a sample is missing (then :func:`lowpass` filters the runs)."""
    n = xt.shape[1]
    if cutoff_hz >= 0.5 * fs_hz or n < 2:
        return xt.copy()
    if not np.isfinite(xt).all():
        return None
    sos, zi, pad, piv = _lowpass_design(order, cutoff_hz, fs_hz)
    padlen = min(pad, n - 1)
    a = b = None
    if padlen > 0:
        m = min(piv, n)
        if m < 3:
            a, b = xt[:, 0], xt[:, n - 1]
        else:  # as _end_value on the (samples, columns) array, rows in the same layout
            w = _end_weights(m)
            a = w @ np.ascontiguousarray(xt[:, :m].T)
            b = w @ np.ascontiguousarray(xt[:, n - m:].T)[::-1]
    return _filtfilt_rows(sos, zi, xt, padlen, a, b)


# ---------------------------------------------------------------------------------------------
# device faults: spikes, dropouts that read as values, reference slip (docs/HARDENING.md)


def find_spikes(pos_mm: np.ndarray, threshold_mm: float, width: int = 5) -> np.ndarray:
    """(n, coils) mask of samples farther than ``threshold_mm`` from the median of the
    ``width`` samples around them (a median/velocity criterion: a real articulator cannot
    leave and come back within two samples). NaN samples are never spikes."""
    x = np.asarray(pos_mm, float)
    if threshold_mm <= 0 or x.shape[0] < width:
        return np.zeros(x.shape[:2], bool)
    dx, dy = _steps_xy(x)
    return _spikes(x, dx, dy, threshold_mm, width)


def _steps_xy(x: np.ndarray):
    """Sample-to-sample steps of x (n, coils, 2), ``(dx, dy)`` each (n - 1, coils): the x and
    y parts apart (an operation over a last axis of 2 pays NumPy's set-up per element)."""
    xs, ys = x[..., 0], x[..., 1]
    return xs[1:] - xs[:-1], ys[1:] - ys[:-1]


def _longer_than(dx: np.ndarray, dy: np.ndarray, limit_mm: float, length,
                 finite: bool = True) -> np.ndarray:
    """``length(dx, dy) > limit_mm`` (with ``finite``: and the length finite), the length
    computed only where |dx| + |dy|, which no length of the step exceeds, passes the limit
    (with a margin far above rounding): most steps are short, and ``hypot`` costs ten simple
    operations. NaN steps are never longer."""
    with np.errstate(invalid="ignore"):
        maybe = np.abs(dx) + np.abs(dy) > limit_mm * (1.0 - 1e-9)
    out = np.zeros(dx.shape, bool)
    if maybe.any():
        with np.errstate(invalid="ignore", over="ignore"):
            h = length(dx[maybe], dy[maybe])
            out[maybe] = (h > limit_mm) & np.isfinite(h) if finite else h > limit_mm
    return out


def _step_sqrt(dx, dy):
    """The step's length as :func:`find_frozen` measures it."""
    return np.sqrt(dx ** 2 + dy ** 2)


def _spikes(x: np.ndarray, dx: np.ndarray, dy: np.ndarray, threshold_mm: float,
            width: int) -> np.ndarray:
    """:func:`find_spikes` from the steps ``dx``, ``dy`` of x (:func:`_steps_xy`)."""
    n = x.shape[0]
    out = np.zeros(x.shape[:2], bool)
    # only a sample that jumps more than half the threshold from a neighbour can be one: with
    # both neighbours nearer, three of the five lie within that half and so does the median
    big = _longer_than(dx, dy, 0.5 * threshold_mm, np.hypot)
    near = np.zeros(x.shape[:2], bool)
    near[1:] |= big
    near[:-1] |= big
    ks, cs = np.nonzero(near)
    if ks.size == 0:
        return out
    h = width // 2
    # the window around each candidate, the end samples repeated beyond the sweep's ends
    rows = np.minimum(np.maximum(ks[:, None] + np.arange(-h, width - h), 0), n - 1)
    win = x[rows, cs[:, None]].transpose(0, 2, 1)  # (m, 2, width)
    # a window without NaN has its median in the middle of its sorted values (NaN sorts last);
    # only windows with a NaN need nanmedian, whose masked-array path costs per call
    srt = np.sort(win, axis=-1)
    med = srt[..., width // 2] if width % 2 else 0.5 * (srt[..., width // 2 - 1]
                                                          + srt[..., width // 2])
    holed = np.isnan(srt[..., -1])
    if holed.any():
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows: no spike
            med[holed] = np.nanmedian(win[holed], axis=-1)
    with np.errstate(invalid="ignore"):
        e = x[ks, cs] - med
        dev = np.hypot(e[:, 0], e[:, 1])
    out[ks[dev > threshold_mm], cs[dev > threshold_mm]] = True
    return out


def find_frozen(pos_mm: np.ndarray, jump_mm: float) -> list[tuple[int, int, int]]:
    """Runs where a coil reads one exact position (both axes, 2+ samples; zeros included)
    entered and left by jumps of more than ``jump_mm`` (one jump at a sweep end): the codes
    a device writes for a lost coil (a constant value, zeros). ``[(coil, start, stop)]`` in
    samples. A coil frozen at its last true position has no jump and is not found
    (docs/HARDENING.md)."""
    x = np.asarray(pos_mm, float)
    if x.shape[0] < 2 or jump_mm <= 0:
        return []
    dx, dy = _steps_xy(x)
    return _frozen(x, dx, dy, jump_mm)


def _frozen(x: np.ndarray, dx: np.ndarray, dy: np.ndarray, jump_mm: float) -> list:
    """:func:`find_frozen` from the steps ``dx``, ``dy`` of x (:func:`_steps_xy`)."""
    n = x.shape[0]
    out = []
    big = _longer_than(dx, dy, jump_mm, _step_sqrt, finite=False)
    if not big.any():  # no jump at all: nothing to find (the usual case)
        return out
    same = (dx == 0.0) & (dy == 0.0)  # (n-1, c): sample k+1 repeats sample k
    # a run is entered by a jump and repeats at once, or repeats up to a jump out: without
    # such a neighbour pair no run can be found
    if not ((big[:-1] & same[1:]).any() or (big[1:] & same[:-1]).any()):
        return out
    # all coils at once: columns laid end to end, a False row between them
    flat = np.vstack([same, np.zeros((1, same.shape[1]), bool)]).T.ravel()
    runs = nan_runs(flat)
    c, a = np.divmod(runs[:, 0], n)
    b = runs[:, 1] - c * n + 1  # the run covers samples a..b-1
    # a NaN neighbour (sentinel) neither confirms nor refutes a jump
    i_in, i_out = np.maximum(a - 1, 0), np.minimum(b - 1, n - 2)
    with np.errstate(invalid="ignore", over="ignore"):  # NaN next to NaN
        jin = np.where(a > 0, _step_sqrt(dx[i_in, c], dy[i_in, c]), np.nan)
        jout = np.where(b < n, _step_sqrt(dx[i_out, c], dy[i_out, c]), np.nan)
    known_in, known_out = np.isfinite(jin), np.isfinite(jout)
    with np.errstate(invalid="ignore"):
        ok = (known_in | known_out) & (~known_in | (jin > jump_mm)) & \
            (~known_out | (jout > jump_mm)) & finite_xy(x[a, c])
    out = [(int(ci), int(i), int(j)) for ci, i, j in zip(c[ok], a[ok], b[ok])]
    return sorted(out)


def find_reference_slip(nose_mm, incisor_mm, fs_hz: float, tolerance_mm: float,
                        window_s: float = 0.25):
    """A lasting change of the nose-incisor distance: when its running median (``window_s``)
    spans more than ``tolerance_mm`` over the sweep, ``(sample, step_mm, span_mm,
    before_mm, after_mm)``: the sample of the running median's largest one-sample change, the
    step there (medians of a window after minus before), the span that was tested, and the
    median distance before and after that sample; else None. Short excursions (spikes, a
    loose sample) do not move a running median."""
    v = reference_vector_mm(nose_mm, incisor_mm)
    return _slip(np.hypot(v[:, 0], v[:, 1]), fs_hz, tolerance_mm, window_s)


def _slip(d: np.ndarray, fs_hz: float, tolerance_mm: float, window_s: float = 0.25):
    """:func:`find_reference_slip` from the nose-incisor distance ``d`` (n,) in mm."""
    ok = np.isfinite(d)
    w = max(3, int(round(window_s * fs_hz)) | 1)
    n_ok = int(np.count_nonzero(ok))
    if tolerance_mm <= 0 or n_ok < 2 * w:
        return None
    dd = d if n_ok == d.size else d[ok]
    if float(dd.max() - dd.min()) <= tolerance_mm:  # a running median stays within the range
        return None
    idx = np.flatnonzero(ok)
    h = w // 2
    padded = np.concatenate([np.full(h, dd[0]), dd, np.full(h, dd[-1])])
    m = np.median(np.lib.stride_tricks.sliding_window_view(padded, w), axis=1)
    core = m[h:len(m) - h]  # away from the ends, where the window is lopsided
    if core.size < 2 or float(core.max() - core.min()) <= tolerance_mm:
        return None
    # a running median keeps a step sharp: its largest one-sample change is the slip
    k = h + int(np.argmax(np.abs(np.diff(core))))
    step = float(np.median(dd[k + 1:k + 1 + w]) - np.median(dd[max(0, k + 1 - w):k + 1]))
    return (int(idx[k + 1]), step, float(core.max() - core.min()),
            float(np.median(dd[:k + 1])), float(np.median(dd[k + 1:])))


# ---------------------------------------------------------------------------------------------
# reference frame


def reference_vector_mm(nose_mm: np.ndarray, incisor_mm: np.ndarray) -> np.ndarray:
    """(n, 2) nose-root -> upper-incisor vectors."""
    return np.asarray(incisor_mm, float) - np.asarray(nose_mm, float)


def circular_mean_deg(angle_rad: np.ndarray) -> float:
    a = np.asarray(angle_rad, float)
    a = a[np.isfinite(a)]
    if a.size == 0:
        return float("nan")
    return float(np.degrees(np.arctan2(np.sin(a).mean(), np.cos(a).mean())))


def rigidity(nose_mm, incisor_mm, tolerance_mm: float):
    """Deviation (mm) of the nose-incisor distance from its median, and the mask beyond
    ``tolerance_mm`` (NaN samples are not masked here: they are missing already)."""
    v = reference_vector_mm(nose_mm, incisor_mm)
    return _rigidity(np.hypot(v[:, 0], v[:, 1]), tolerance_mm)


def _median_1d(a: np.ndarray) -> float:
    """``np.median`` of a 1-D array without NaN (its middle value, or the mean of the middle
    two), from one partition without np.median's per-call set-up."""
    k = a.size // 2
    if a.size % 2:
        return np.partition(a, k)[k]
    p = np.partition(a, (k - 1, k))
    return (p[k - 1] + p[k]) / 2


def _rigidity(dist: np.ndarray, tolerance_mm: float):
    """:func:`rigidity` from the nose-incisor distance ``dist`` (n,) in mm."""
    # nanmedian's own 1-D path: the median of the non-NaN values
    med = _median_1d(dist[~np.isnan(dist)]) if np.isfinite(dist).any() else np.nan
    dev = dist - med
    with np.errstate(invalid="ignore"):
        bad = np.abs(dev) > tolerance_mm
    return dev, bad, float(med)


def _check_references(roles, pos_mm, name: str):
    missing = [r for r in ("nose", "upper_incisor") if r not in roles]
    if missing:
        raise DataError(f"sweep {name!r}: no coil with role {' or '.join(map(repr, missing))} "
                        f"(roles: {list(roles)}); head correction needs nose and upper_incisor")
    i_n, i_i = roles.index("nose"), roles.index("upper_incisor")
    for role, i in (("nose", i_n), ("upper_incisor", i_i)):
        if not finite_xy(pos_mm[:, i, :]).any():
            raise DataError(f"sweep {name!r}: reference coil {role!r} (coil {i}) has no valid "
                            f"sample (all NaN or masked)")
    return i_n, i_i


def _masked_positions(sweep) -> np.ndarray:
    pos = np.array(sweep.pos_mm, dtype=float, copy=True)
    if not sweep.valid.all():
        pos[~sweep.valid] = np.nan
    return pos


def _plate_angles(sw, pos, keep) -> np.ndarray | None:
    """Per-sample occlusal-plane direction (back -> front coil, rad) of a bite-plate trial, or
    None when the sweep has no plate coils."""
    if not all(r in sw.roles for r in PLATE_ROLES):
        return None
    f, b = pos[:, sw.roles.index("occlusal_front")], pos[:, sw.roles.index("occlusal_back")]
    w = f - b
    ok = keep & finite_xy(w) & (np.hypot(w[:, 0], w[:, 1]) > 1.0)
    return np.where(ok, np.arctan2(w[:, 1], w[:, 0]), np.nan)


def reference_from_sweeps(sweeps, options: dict | None = None, session_reference=None,
                          all_sweeps: bool = False) -> dict:
    """The session's reference (``reference.json`` content) from rest or bite-plate sweeps.

    session_reference: the session's ``reference`` section. Its ``method`` picks the
    correction: ``two_point`` (default: nose and upper incisor, 2D), ``rigid_3d`` (three or
    more ``sensors``, :mod:`pipeline.rigid3d`) or ``none`` (an already head-corrected corpus:
    its ``frame`` is recorded and the anatomy check still runs). all_sweeps: the sweeps are the
    session's pattern sweeps (it has no rest or bite-plate trial): the angle is then the median
    of the sweeps' own mean angles (method ``session_median``; a sweep's deviation from it is in
    its QC), robust to the few sweeps whose head sits unusually.

    angle_deg: the nose-root -> upper-incisor direction that every sweep is turned to. Rest
    trials (and a bite-plate trial without plate coils) give its circular mean over all valid,
    rigid samples: the head's mean pose in the device frame. A bite-plate trial whose coils
    have the roles ``occlusal_front`` and ``occlusal_back`` gives the occlusal plane for the
    final rotation: the angle is chosen so that the plate's back -> front direction comes out
    along +x (method ``bite_plate_occlusal``). distance_mm: median nose-incisor distance. With
    no sweeps the method is ``per_sweep_mean`` (each sweep then uses its own mean angle).
    """
    o = options_with_defaults(options)
    sref = dict(session_reference or {})
    kind = sref.get("method") or "two_point"
    if kind == "none":
        return {"method": "none", "angle_deg": None, "distance_mm": None,
                "frame": sref.get("frame") or "as recorded (already head-corrected)",
                "sweeps": [{"name": sw.name} for sw in sweeps], "n_samples": 0}
    if kind == "rigid_3d":
        from pipeline.rigid3d import REFERENCE_ROLES_3D, reference_3d

        roles = sref.get("sensors") or [r for r in REFERENCE_ROLES_3D
                                        if sweeps and r in sweeps[0].roles]
        if not sweeps:
            return {"method": "rigid_3d", "angle_deg": None, "reference_roles": roles,
                    "template_mm": None, "sweeps": [], "n_samples": 0,
                    "note": "no readable sweep to build the reference shape from"}
        out = reference_3d(sweeps, roles)
        out["source"] = "all sweeps" if all_sweeps else "rest or bite-plate trials"
        plates = [sw for sw in sweeps if all(r in sw.roles for r in PLATE_ROLES)
                  and sw.attrs.get("kind") == "bite_plate"]
        if plates:
            _occlusal_3d(out, plates, o)
        return out
    method = "bite_plate" if o["reference_angle"] == "bite_plate" else "session_mean"
    if all_sweeps:
        method = SESSION_MEDIAN
    angles, dists, used, offsets = [], [], [], []
    for sw in sweeps:
        pos = _masked_positions(sw)
        i_n, i_i = _check_references(sw.roles, pos, sw.name)
        dev, bad, _ = rigidity(pos[:, i_n], pos[:, i_i], o["rigidity_tolerance_mm"])
        v = reference_vector_mm(pos[:, i_n], pos[:, i_i])
        keep = finite_xy(v) & ~bad
        a = np.arctan2(v[:, 1], v[:, 0])
        angles.append(a[keep])
        dists.append(np.hypot(v[keep, 0], v[keep, 1]))
        u = {"name": sw.name, "n_samples": int(keep.sum()),
             "angle_deg": circular_mean_deg(a[keep]) if keep.any() else None}
        plate = _plate_angles(sw, pos, keep)
        if plate is not None:
            ok = np.isfinite(plate)
            offsets.append(plate[ok] - a[ok])  # occlusal plane relative to nose -> incisor
            u["n_plate_samples"] = int(ok.sum())
        used.append(u)
    if not used or sum(u["n_samples"] for u in used) == 0:
        return {"method": PER_SWEEP, "angle_deg": None, "distance_mm": None, "sweeps": used,
                "n_samples": 0}
    a = np.concatenate(angles)
    d = np.concatenate(dists)
    mean = circular_mean_deg(a)
    if method == SESSION_MEDIAN:
        own = np.array([u["angle_deg"] for u in used if u["angle_deg"] is not None], float)
        rel = (own - mean + 180.0) % 360.0 - 180.0  # about the pooled mean: no wrap-around
        med = float(mean + np.median(rel))
        return {"method": method, "angle_deg": med, "pooled_mean_angle_deg": mean,
                "sweep_angle_spread_deg": float(np.ptp(rel)),
                "sweep_angle_iqr_deg": float(np.subtract(*np.percentile(rel, [75, 25]))),
                "distance_mm": float(np.median(d)), "sweeps": used, "n_samples": int(a.size),
                "source": "all sweeps (no rest or bite-plate trial)"}
    out = {"method": method, "angle_deg": mean,
           "angle_sd_deg": float(np.degrees(np.std(np.angle(np.exp(1j * (a - np.radians(
               mean))))))),
           "distance_mm": float(np.median(d)), "sweeps": used, "n_samples": int(a.size)}
    off = np.concatenate(offsets) if offsets else np.empty(0)
    if off.size:
        delta = circular_mean_deg(off)
        # turned to -delta, the nose -> incisor line puts the occlusal plane at 0 deg
        out.update({"method": "bite_plate_occlusal", "angle_deg": -delta,
                    "occlusal_offset_deg": delta,
                    "occlusal_offset_sd_deg": float(np.degrees(np.std(np.angle(np.exp(
                        1j * (off - np.radians(delta))))))),
                    "device_mean_angle_deg": mean, "n_plate_samples": int(off.size)})
    elif method == "bite_plate":
        out["note"] = ("no coils with roles occlusal_front and occlusal_back: the mean "
                       "reference direction while the plate is held")
    return out


def _occlusal_3d(ref: dict, plates, options: dict) -> None:
    """Turn a 3D reference shape about its lateral axis so that the bite plate's back ->
    front line (coils ``occlusal_back``, ``occlusal_front``, measured in the bite-plate trial
    after the rigid fit) comes out along +x: the occlusal frame (in place)."""
    from pipeline.rigid3d import correct_3d, sweep_xyz

    d = []
    for sw in plates:
        head, valid, _ = correct_3d(sweep_xyz(sw), sw.roles, sw.fs_hz, ref, options, sw.name)
        f = head[:, sw.roles.index("occlusal_front"), :2]
        b = head[:, sw.roles.index("occlusal_back"), :2]
        w = f - b
        ok = np.isfinite(w).all(axis=1)
        d.append(np.arctan2(w[ok, 1], w[ok, 0]))
    a = np.concatenate(d) if d else np.empty(0)
    if a.size == 0:
        ref["note"] = "bite-plate trial without valid plate samples: frame not turned"
        return
    delta = np.radians(circular_mean_deg(a))
    c, s = np.cos(-delta), np.sin(-delta)
    tpl = np.asarray(ref["template_mm"], float)
    x, y = tpl[:, 0].copy(), tpl[:, 1].copy()
    tpl[:, 0], tpl[:, 1] = c * x - s * y, s * x + c * y
    ref["template_mm"] = tpl.tolist()
    ref["occlusal_offset_deg"] = float(np.degrees(delta))
    ref["frame"] += "; turned into the occlusal plane of the bite-plate trial"


def rigid_transform(pos_mm: np.ndarray, nose_mm: np.ndarray, incisor_mm: np.ndarray,
                    reference_angle_rad: float):
    """Apply the per-sample head-fixed transform to every coil.

    pos_mm: (n, coils, 2); nose_mm, incisor_mm: (n, 2) (already low-passed). Returns
    ``(head_pos_mm, rotation_rad (n,))``: p' = R(phi) (p - incisor), phi = ref - angle(t).
    """
    v = reference_vector_mm(nose_mm, incisor_mm)
    phi = reference_angle_rad - np.arctan2(v[:, 1], v[:, 0])
    return _rotate(pos_mm, incisor_mm, np.cos(phi)[:, None], np.sin(phi)[:, None]), phi


def _rotate(pos_mm, incisor_mm, c, s):
    """R(phi) (p - incisor) with c, s (n, 1) the cosine and sine of phi."""
    # per coil and axis along the samples: broadcasting the per-sample values over a few
    # coils (or over a last axis of 2) pays NumPy's loop set-up per sample
    c, s = c[:, 0], s[:, 0]
    dx = pos_mm[..., 0].T - incisor_mm[:, 0]  # (coils, n)
    dy = pos_mm[..., 1].T - incisor_mm[:, 1]
    out = np.empty(pos_mm.shape[:-1] + (2,), dtype=dx.dtype)
    o = out.T  # (2, coils, n) view
    o[0] = c * dx - s * dy
    o[1] = s * dx + c * dy
    return out


def _as_slice(idx: list):
    """``idx`` (ascending indices) as a slice when they are adjacent (indexing then gives a
    view, not a copy), else the list itself."""
    if idx and idx[-1] - idx[0] == len(idx) - 1:
        return slice(idx[0], idx[-1] + 1)
    return idx


def _correct_positions(pos: np.ndarray, roles, fs_hz: float, reference_angle_deg, o: dict,
                       name: str):
    """:func:`correct_positions` on ``pos``, a float array of its own (changed in place), with
    the options ``o`` complete (:func:`options_with_defaults`)."""
    roles = list(roles)
    n = pos.shape[0]
    i_n, i_i = _check_references(roles, pos, name)

    # device faults first: lost-coil codes and spikes become gaps, a slipped
    # reference coil rejects the sweep (its frame would change mid-sweep)
    # plate coils only matter in the bite-plate trial (the reference); elsewhere they read zeros
    used = [j for j, r in enumerate(roles) if r != "other" and r not in PLATE_ROLES]
    repairs = []
    spike_mm = float(o["spike_mm"])
    sub = pos[:, _as_slice(used)]  # a view, no copy, when the coils are adjacent
    # the steps once for both tests; again only when a lost-coil run changed the samples
    dx, dy = _steps_xy(sub) if n >= 2 else (None, None)
    frozen = _frozen(sub, dx, dy, spike_mm) if n >= 2 and spike_mm > 0 else []
    for c, a, b in frozen:
        c = used[c]
        kind = "zeros" if np.all(pos[a, c] == 0.0) else "constant"
        pos[a:b, c] = np.nan
        repairs.append({"coil": c, "role": roles[c], "kind": kind, "start_s": a / fs_hz,
                        "end_s": b / fs_hz})
    if frozen:
        sub = pos[:, _as_slice(used)]
        dx, dy = _steps_xy(sub)
    if spike_mm > 0 and n >= 5:
        spikes = _spikes(sub, dx, dy, spike_mm, 5)
    else:
        spikes = np.zeros(sub.shape[:2], bool)
    ks, js = np.nonzero(spikes)
    n_spikes = int(ks.size)
    for k, j in zip(ks, js):
        c = used[j]
        pos[k, c] = np.nan
        repairs.append({"coil": int(c), "role": roles[c], "kind": "spike",
                        "start_s": k / fs_hz, "end_s": (k + 1) / fs_hz})
    v = reference_vector_mm(pos[:, i_n], pos[:, i_i])
    dist = np.hypot(v[:, 0], v[:, 1])  # the nose-incisor distance: slip and rigidity
    slip = _slip(dist, fs_hz, float(o["slip_tolerance_mm"]))
    if slip is not None:
        k, step, span, before, after = slip
        raise DataError(f"sweep {name!r}: reference coil slipped at {k / fs_hz:.3f} s "
                        f"(sample {k}): the nose-incisor distance (its 0.25 s running median) "
                        f"spans {span:.2f} mm over the sweep, more than slip_tolerance_mm "
                        f"{o['slip_tolerance_mm']:g} mm; median {before:.2f} mm before and "
                        f"{after:.2f} mm after, a step of {step:+.2f} mm there")

    # rigidity on the raw references: a loose coil shows as a changing distance
    dev, bad, med = _rigidity(dist, o["rigidity_tolerance_mm"])
    any_bad = bool(bad.any())
    if any_bad:
        pos[bad, i_n, :] = np.nan
        pos[bad, i_i, :] = np.nan

    pos, gaps = _fill_gaps(pos, fs_hz, o["max_gap_s"])
    order = int(o["filter_order"])
    refs = lowpass(pos[:, [i_n, i_i], :], fs_hz, o["reference_lowpass_hz"], order)
    nose, inc = refs[:, 0], refs[:, 1]
    ok_ref = finite_xy(refs[:, 0]) & finite_xy(refs[:, 1])
    if not ok_ref.any():
        raise DataError(f"sweep {name!r}: no sample has both reference coils valid after "
                        f"rigidity masking and gap filling")
    v = reference_vector_mm(nose, inc)
    ang = np.arctan2(v[:, 1], v[:, 0])
    own_angle = circular_mean_deg(ang[ok_ref])
    angle_deg = own_angle if reference_angle_deg is None else float(reference_angle_deg)

    # as rigid_transform, each coil turned once: the references define the frame and come out
    # as their own filtered positions (incisor at the origin, nose on the reference
    # direction); only the other coils get the articulator filter
    phi = np.radians(angle_deg) - ang
    cos, sin = np.cos(phi)[:, None], np.sin(phi)[:, None]
    head = np.empty_like(pos)
    head[:, slice(i_n, i_n + 2) if i_i == i_n + 1 else [i_n, i_i]] = _rotate(refs, inc, cos,
                                                                              sin)
    others = [j for j in range(pos.shape[1]) if j not in (i_n, i_i)]
    if others:
        sel = _as_slice(others)
        # turned and filtered as (coil, axis, sample) rows: the layout the filter runs in,
        # the same numbers as _rotate and lowpass on (sample, coil, axis)
        p = np.ascontiguousarray(pos[:, sel].transpose(1, 2, 0))
        c1, s1 = cos[:, 0], sin[:, 0]
        dx, dy = p[:, 0] - inc[:, 0], p[:, 1] - inc[:, 1]
        rot = np.empty_like(p)
        rot[:, 0] = c1 * dx - s1 * dy
        rot[:, 1] = s1 * dx + c1 * dy
        k = rot.shape[0]
        filt = _lowpass_rows(rot.reshape(2 * k, n), fs_hz, o["articulator_lowpass_hz"], order)
        if filt is None:  # gaps left: each run of finite samples on its own
            head[:, sel] = lowpass(np.ascontiguousarray(rot.transpose(2, 0, 1)), fs_hz,
                                   o["articulator_lowpass_hz"], order)
        else:
            head[:, sel] = filt.reshape(k, 2, n).transpose(2, 0, 1)
    valid = finite_xy(head)
    if any_bad:
        valid &= ~bad[:, None]
    invalid = ~valid
    any_invalid = bool(invalid.any())
    if any_invalid:
        head[invalid] = np.nan

    absdev = np.sort(np.abs(dev[np.isfinite(dev)]))
    if absdev.size:  # linear-interpolated percentiles (np.percentile's default), cheaper
        p50, p95, p99 = np.interp(np.array([0.5, 0.95, 0.99]) * (absdev.size - 1),
                                  np.arange(absdev.size), absdev)
    else:
        p50 = p95 = p99 = np.nan
    turn = np.degrees(-phi)  # head angle relative to the reference pose
    fill_n = sum(b - a for _, a, b in gaps["filled"])
    left_n = sum(b - a for _, a, b in gaps["left"])
    # np.nanmin/nanmax of a float array are these reductions (NaN skipped), minus the set-up
    turn_range = [float(np.fmin.reduce(turn)), float(np.fmax.reduce(turn))] \
        if np.isfinite(turn).any() else [None, None]
    qc = {
        "n_samples": int(n),
        "reference_angle_deg": angle_deg,
        "reference_angle_source": "sweep_mean" if reference_angle_deg is None else "session",
        "sweep_mean_angle_deg": own_angle,
        # how far this sweep's mean head pose sits from the session's reference pose
        "deviation_from_reference_deg": float((own_angle - angle_deg + 180.0) % 360.0 - 180.0),
        "reference_distance_median_mm": med,
        "rigidity_tolerance_mm": float(o["rigidity_tolerance_mm"]),
        "n_masked_rigidity": int(bad.sum()) if any_bad else 0,
        "rigidity_dev_max_mm": float(absdev[-1]) if absdev.size else float("nan"),
        "rigidity_dev_p50_mm": float(p50),
        "rigidity_dev_p95_mm": float(p95),
        "rigidity_dev_p99_mm": float(p99),
        "gaps_filled": len(gaps["filled"]),
        "gap_samples_filled": int(fill_n),
        "gaps_left": len(gaps["left"]),
        "gap_samples_left": int(left_n),
        "gaps_left_list": [{"coil": c, "role": roles[c], "start_s": a / fs_hz,
                            "end_s": b / fs_hz} for c, a, b in gaps["left"]],
        "n_invalid_samples": int(invalid.any(axis=1).sum()) if any_invalid else 0,
        "repairs": repairs,  # lost-coil codes and spikes made gaps (then filled or left)
        "n_spikes": n_spikes,
        "head_angle_range_deg": turn_range,
        "filters": {"reference_lowpass_hz": float(o["reference_lowpass_hz"]),
                    "articulator_lowpass_hz": float(o["articulator_lowpass_hz"]),
                    "order": order, "max_gap_s": float(o["max_gap_s"])},
        # per-sample arrays: /qc datasets in the HDF5 (not in the JSON)
        "rigidity_dev_mm": dev,
        "head_angle_deg": turn,
        "incisor_mm": inc,
    }
    return head, valid, qc


def correct_sweep(sweep, reference: dict | None = None, options: dict | None = None):
    """Head-corrected copy of a ``Sweep`` and its QC dict (arrays included).

    reference: ``reference.json`` content; None or method ``per_sweep_mean`` uses the sweep's
    own mean angle; method ``rigid_3d`` fits the 3D references (:mod:`pipeline.rigid3d`);
    method ``none`` keeps the recorded frame (an already corrected corpus). The anatomy check
    (:mod:`pipeline.anatomy`) then runs on the result (option ``anatomy_check``): a failure is
    a DataError that names the likely axes or channel mistake.
    """
    o = options_with_defaults(options)
    method = (reference or {}).get("method", PER_SWEEP)
    prov = dict(sweep.provenance)
    extra = dict(sweep.extra)
    if method == "none":
        valid = sweep.valid.copy()
        head = _masked_positions(sweep)
        qc = {"n_samples": int(sweep.n_samples), "reference_method": "none",
              "reference_angle_deg": None, "reference_angle_source": "none",
              "frame": reference.get("frame", ""),
              "n_invalid_samples": int((~valid).any(axis=1).sum())}
        prov["headcorrect"] = {"method": "none", "frame": qc["frame"]}
    elif method == "rigid_3d":
        from pipeline.rigid3d import correct_3d, sweep_xyz

        if reference.get("template_mm") is None:
            raise DataError(f"sweep {sweep.name!r}: the session's 3D reference shape could not "
                            f"be built ({reference.get('note', 'no reference sweeps')})")
        xyz, valid, qc = correct_3d(sweep_xyz(sweep), sweep.roles, sweep.fs_hz, reference, o,
                                    sweep.name)
        head = xyz[..., :2]
        extra["z_mm"] = xyz[..., 2]  # lateral in the head frame: 0 on the midsagittal plane
        prov["headcorrect"] = {"method": "rigid_3d", "filters": qc["filters"],
                               "reference_roles": qc["reference_roles"],
                               "rigidity_tolerance_mm": qc["rigidity_tolerance_mm"]}
    else:
        angle = None
        if reference and method != PER_SWEEP and reference.get("angle_deg") is not None:
            angle = float(reference["angle_deg"])
        head, valid, qc = _correct_positions(_masked_positions(sweep), sweep.roles,
                                             sweep.fs_hz, angle, o, sweep.name)
        qc["reference_method"] = method
        prov["headcorrect"] = {"filters": qc["filters"],
                               "rigidity_tolerance_mm": qc["rigidity_tolerance_mm"]}
    if o.get("anatomy_check", True):
        from pipeline.anatomy import require_anatomy

        qc["anatomy"] = require_anatomy(head, valid, sweep.roles, sweep.fs_hz, sweep.name)
    attrs = dict(sweep.attrs)
    attrs.update({"frame": "head", "reference_angle_deg": qc["reference_angle_deg"],
                  "reference_method": qc["reference_method"]})
    return sweep.copy(pos_mm=head, valid=valid, attrs=attrs, provenance=prov,
                      extra=extra), qc


def qc_scalars(qc: dict) -> dict:
    """The JSON-able part of a QC dict (per-sample arrays dropped)."""
    return {k: v for k, v in qc.items() if not (isinstance(v, np.ndarray) and v.ndim > 0)}
