"""Corpus normalisation of the raw parameters to the seed's ranges (seed 2.1).

Every parameter's mapping is piecewise linear through anchors in raw units:

- ``LJawH``: 0 at the highest jaw among the targets (closed), 1 at the lowest (most open).
- ``LipH``: 0 at the neutral (rest) value, +1 at the targets' maximum closure (largest raw),
  -1 at their maximum opening (smallest raw); linear on each side of the neutral.
- ``TongueTipH``, ``TongueBackH``: 0 at the targets' minimum (relaxed), 1 at their maximum.
- ``LLipR``: raw values below the labiodental threshold (raw < 0, the threshold is already
  subtracted by equation 3c) are truncated to 0, then 1 at the targets' maximum.
- ``LipW``: 0 at the neutral (rest) width, +1 at the narrowest target width, -1 at the widest.

A mapping is stored as ``{"raw_at": {"-1"?, "0", "1"}, "neutral", "clip_below_zero", ...}``
in ``normalisation.json`` with the sweeps that set each anchor; :func:`normalise` and
:func:`denormalise` apply and invert it (synthesis turns model values back into raw units).
"""

from __future__ import annotations

import json

import numpy as np

from pipeline.errors import InputError
from pipeline.parameters import UNITS

FORMAT = "massy-normalisation"
REST_EDGE_S = 0.3  # rest frames at the start and end of a sweep when there are no rest trials

#: how each parameter is anchored (see the module docstring)
SCHEME = {"LJawH": "min_max_reversed", "LipH": "neutral_piecewise", "TongueTipH": "min_max",
          "TongueBackH": "min_max", "LLipR": "truncated_max", "LipW": "neutral_piecewise_reversed"}


def _extreme(values, sweeps, fn):
    v = np.asarray(values, float)
    ok = np.isfinite(v)
    if not ok.any():
        return np.nan, ""
    i = int(np.nonzero(ok)[0][fn(v[ok])])
    return float(v[i]), sweeps[i]


def anchors(param: str, target_raw, target_sweeps, neutral: float = np.nan,
            neutral_sweeps=()) -> dict:
    """The mapping of one parameter from its raw target values over the corpus.

    target_raw: (n,) raw values of all targets (NaN skipped); target_sweeps: sweep id per value.
    neutral: raw rest value (needed for LipH and LipW)."""
    sw = list(target_sweeps)
    hi, hi_sw = _extreme(target_raw, sw, np.argmax)
    lo, lo_sw = _extreme(target_raw, sw, np.argmin)
    scheme = SCHEME[param]
    m = {"param": param, "scheme": scheme, "units": UNITS[param],
         "n_targets": int(np.isfinite(np.asarray(target_raw, float)).sum()),
         "neutral": float(neutral), "neutral_sweeps": sorted(set(neutral_sweeps)),
         "clip_below_zero": False}
    if not np.isfinite(hi):
        m.update(raw_at={}, set_by={}, direction=0, usable=False,
                 reason="no finite target values")
        return m
    if hi - lo <= 1e-9 * max(1.0, abs(hi)):
        m.update(raw_at={"0": lo}, set_by={"0": lo_sw}, direction=0, usable=False,
                 reason=f"degenerate range: every target is {lo:g} {UNITS[param]}")
        return m
    if scheme == "min_max":
        raw_at, set_by, direction = {"0": lo, "1": hi}, {"0": lo_sw, "1": hi_sw}, 1
    elif scheme == "min_max_reversed":
        raw_at, set_by, direction = {"0": hi, "1": lo}, {"0": hi_sw, "1": lo_sw}, -1
    elif scheme == "truncated_max":
        raw_at, set_by, direction = {"0": 0.0, "1": hi}, {"0": "threshold", "1": hi_sw}, 1
        m["clip_below_zero"] = True
        if hi <= 0:  # nothing above the threshold (no labiodentals): every target is 0
            m.update(raw_at=raw_at, set_by=set_by, direction=direction, usable=True,
                     all_zero=True, reason="no target above the threshold")
            return m
    elif scheme == "neutral_piecewise":
        raw_at = {"-1": lo, "0": neutral, "1": hi}
        set_by, direction = {"-1": lo_sw, "0": "rest", "1": hi_sw}, 1
    else:  # neutral_piecewise_reversed: narrower width -> positive
        raw_at = {"-1": hi, "0": neutral, "1": lo}
        set_by, direction = {"-1": hi_sw, "0": "rest", "1": lo_sw}, -1
    m.update(raw_at=raw_at, set_by=set_by, direction=direction)
    usable, reason = _check(raw_at, direction)
    m.update(usable=usable, reason=reason)
    return m


def _check(raw_at: dict, direction: int):
    keys = sorted(raw_at, key=float)
    vals = [raw_at[k] for k in keys]
    if not all(np.isfinite(vals)):
        return False, "an anchor is not finite (no neutral value?)"
    d = np.diff(vals) * direction
    if np.any(d <= 0):
        return False, f"anchors not monotonic: {dict(zip(keys, vals))}"
    return True, ""


def normalise(param: str, raw, norm: dict):
    """Raw values of ``param`` (its raw units) -> normalised; ``norm``: the loaded
    normalisation (or one parameter's mapping). Not clipped, except LLipR's truncation."""
    m = norm["parameters"][param] if "parameters" in norm else norm
    x = np.asarray(raw, dtype=float)
    if not m.get("usable", False):
        return np.full(x.shape, np.nan)
    if m.get("all_zero"):
        return np.where(np.isfinite(x), 0.0, np.nan)
    if m.get("clip_below_zero"):
        x = np.where(x < 0, 0.0, x)
    keys = sorted(m["raw_at"], key=float)
    ys = np.array([float(k) for k in keys])
    xs = np.array([m["raw_at"][k] for k in keys])
    return _piecewise(x, xs, ys)


def denormalise(param: str, value, norm: dict):
    """Normalised values -> raw units (inverse of :func:`normalise`; LLipR 0 -> threshold)."""
    m = norm["parameters"][param] if "parameters" in norm else norm
    y = np.asarray(value, dtype=float)
    if not m.get("usable", False):
        return np.full(y.shape, np.nan)
    if m.get("all_zero"):
        return np.where(np.isfinite(y), 0.0, np.nan)
    keys = sorted(m["raw_at"], key=float)
    ys = np.array([float(k) for k in keys])
    xs = np.array([m["raw_at"][k] for k in keys])
    return _piecewise(y, ys, xs)


def _piecewise(x, xs, ys):
    """Piecewise-linear map through (xs, ys), extrapolating the end pieces linearly."""
    order = np.argsort(xs)
    xs, ys = xs[order], ys[order]
    out = np.interp(x, xs, ys)
    lo = x < xs[0]
    hi = x > xs[-1]
    out = np.where(lo, ys[0] + (x - xs[0]) * (ys[1] - ys[0]) / (xs[1] - xs[0]), out)
    out = np.where(hi, ys[-1] + (x - xs[-1]) * (ys[-1] - ys[-2]) / (xs[-1] - xs[-2]), out)
    return np.where(np.isfinite(x), out, np.nan)


def rest_values(t_s, track, edge_s: float = REST_EDGE_S, whole: bool = False):
    """Rest samples of a track: the whole track (a rest trial) or its first and last
    ``edge_s`` seconds; NaN-free 1-D array."""
    t = np.asarray(t_s, float)
    x = np.asarray(track, float)
    if not whole:
        sel = (t <= t[0] + edge_s) | (t >= t[-1] - edge_s)
        x = x[sel]
    return x[np.isfinite(x)]


def pause_values(t_s, track, starts_s, ends_s, kinds, still_fraction: float = 0.2):
    """Still samples of a track inside its pause segments: samples whose speed is below
    ``still_fraction`` of the sweep's 95th-percentile speed; NaN-free 1-D array."""
    t = np.asarray(t_s, float)
    x = np.asarray(track, float)
    if len(x) < 3:
        return x[np.isfinite(x)]
    v = np.abs(np.gradient(x, t))
    fin = np.isfinite(v)
    if not fin.any():
        return np.empty(0)
    still = v <= still_fraction * np.percentile(v[fin], 95)
    sel = np.zeros(len(t), bool)
    for a, b, k in zip(starts_s, ends_s, kinds):
        if str(k) == "pause":
            sel |= (t >= a) & (t < b)
    x = x[sel & still & np.isfinite(x)]
    return x


def normalisation_flags(doc: dict) -> list[str]:
    """Visible warnings about a normalisation: unusable (degenerate or inverted) ranges and
    parameters that are 0 throughout."""
    out = []
    for p, m in doc["parameters"].items():
        if not m.get("usable", False):
            out.append(f"{p}: not normalised ({m.get('reason', 'unusable')}); its values are NaN")
        elif m.get("all_zero"):
            out.append(f"{p}: every target is at or below the threshold ({m.get('reason')}): "
                       f"0 throughout")
    return out


def aggregate_estimates(per_sweep: dict) -> dict:
    """Corpus summary of the per-sweep coefficient estimates: median slope, count, range."""
    out = {}
    names = sorted({k for est in per_sweep.values() for k in (est or {})})
    for k in names:
        vals = [est[k]["slope"] for est in per_sweep.values() if est and est.get(k)]
        if vals:
            out[k] = {"median": float(np.median(vals)), "n_sweeps": len(vals),
                      "min": float(np.min(vals)), "max": float(np.max(vals))}
    return out


def build_normalisation(targets: list[tuple[str, dict]], neutrals: dict, estimates: dict,
                        calibration: dict | None = None) -> dict:
    """The normalisation document.

    targets: ``[(sweep_id, targets_table), ...]`` of usable sweeps; neutrals: param ->
    ``(value, [sweep ids])``; estimates: sweep id -> per-sweep estimate dict."""
    from pipeline.inventory import PARAMETERS

    doc = {"format": FORMAT, "format_version": 1, "parameters": {},
           "sweeps": sorted({s for s, _ in targets}), "calibration": calibration or {},
           "estimates": {"per_sweep": estimates, "corpus": aggregate_estimates(estimates)}}
    for p in PARAMETERS:
        raw, sw = [], []
        for sid, tab in targets:
            vals = np.asarray(tab.get(f"value_{p}", []), float)
            raw.extend(vals.tolist())
            sw.extend([sid] * len(vals))
        nv, nsw = neutrals.get(p, (np.nan, []))
        doc["parameters"][p] = anchors(p, raw, sw, nv, nsw)
    doc["flags"] = normalisation_flags(doc)
    return doc


def load_normalisation(path) -> dict:
    """Read ``normalisation.json`` (as written by the normalise step)."""
    try:
        with open(path, encoding="utf-8") as fh:
            doc = json.load(fh)
    except FileNotFoundError:
        raise InputError(path, "file", "a normalisation.json", "no such file") from None
    except json.JSONDecodeError as e:
        raise InputError(path, "file", "JSON", str(e)) from None
    if doc.get("format") != FORMAT or "parameters" not in doc:
        raise InputError(path, "format", repr(FORMAT), repr(doc.get("format")))
    return doc


def neutral_values(params: list[tuple[str, dict]], edge_s: float,
                   segments: dict | None = None) -> tuple[dict, str, bool]:
    """``(param -> (median raw rest value, [sweeps]), source, flagged)``.

    The neutral (rest) position comes from, in this order: rest trials (whole sweeps); still
    samples inside the sweeps' pause segments (``segments``: sweep -> table), where the
    parameter moves at less than a fifth of its sweep's 95th-percentile speed; else the first
    and last ``edge_s`` of every sweep, flagged (a speaker may already move there). LipW
    falls back to the lip-width stage's per-sweep neutral widths."""
    from pipeline.inventory import PARAMETERS

    rest = [(s, d) for s, d in params if d["attrs"].get("kind") in ("rest",)]
    with_pauses = [(s, d) for s, d in params if segments and s in segments
                   and "pause" in list(segments[s].get("kind", []))]
    if rest:
        source, flagged = "rest trials", False
    elif with_pauses:
        source, flagged = "still samples in the pauses of the sweeps' labels", False
    else:
        source, flagged = f"first/last {edge_s} s of every sweep (no rest trials, no pauses)", True
    out = {}
    for p in PARAMETERS:
        vals, sw = [], []
        for sid, d in (rest or with_pauses or params):
            if p not in d:
                continue
            if rest:
                v = rest_values(d["t_s"], d[p], edge_s, True)
            elif with_pauses:
                seg = segments[sid]
                v = pause_values(d["t_s"], d[p], seg["start_s"], seg["end_s"], seg["kind"])
            else:
                v = rest_values(d["t_s"], d[p], edge_s, False)
            if len(v):
                vals.append(v)
                sw.append(sid)
        if not vals and p == "LipW":
            nv = [(s, d["attrs"].get("lipw_neutral_px", np.nan)) for s, d in params]
            nv = [(s, float(v)) for s, v in nv if v is not None and np.isfinite(float(v))]
            if nv:
                out[p] = (float(np.median([v for _, v in nv])), [s for s, _ in nv])
                continue
        out[p] = (float(np.median(np.concatenate(vals))), sw) if vals else (np.nan, [])
    return out, source, flagged
