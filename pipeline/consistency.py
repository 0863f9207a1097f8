"""Cross-sweep consistency of a speaker's session (docs/CONSISTENCY.md).

Within one session the coils stay glued where they are and the device, its unit and its
channel map stay the same. So measures that do not depend on head motion agree from sweep to
sweep, and a sweep that disagrees with the session's median was exported in another unit,
recorded with channels swapped, or filmed with another camera setting. Per sweep:

- ``distance_mm[a|b]``: the median distance between the coils of roles ``a`` and ``b`` over
  the sweep (a head movement moves both coils: the distance stays);
- ``range_mm[role]``: how far an articulator moves, the 5-95 percentile spread of its
  distance to the upper incisor;
- ``frame_px``: the video's frame size (width, height), when the sweep has a video.

:func:`check_session` compares each sweep with the medians over the session's sweeps (at
least ``min_sweeps`` of them have the measure) and gives each sweep a verdict:

- rejected: the reference distance (nose-upper incisor, a rigid pair) is off the median by
  more than ``reference_tolerance_mm``; or all distances together are scaled (the median
  ratio of the sweep's distances to the session's is outside ``1/scale_factor ..
  scale_factor``: another unit); or a pair with a reference coil is off by more than
  ``pair_tolerance_mm`` and ``pair_factor`` (a reference coil swapped with another);
- flagged (kept, with a warning in the report): another pair or an articulator's range off
  by more than ``pair_factor`` / ``range_factor``;
- the video: a frame size that differs from the one most of the session's videos have.
  Lip width in px depends on the frame size (and the normalisation on its neutral width), so
  the sweep gets no LipW rather than a width on another scale.

Pure functions on numpy arrays, except :func:`session_features`, which reads the raw files.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.sweep import PLATE_ROLES, REFERENCE_ROLES

#: pair findings shown per sweep (the rest are counted)
SHOWN_PAIRS = 3
#: pairs and ranges are measured between coils with these roles only
SKIP_ROLES = ("other",) + tuple(PLATE_ROLES)


def _pair(a: str, b: str) -> str:
    return "|".join(sorted((a, b)))


def sweep_features(pos_mm: np.ndarray, roles, valid: np.ndarray | None = None) -> dict:
    """The head-motion-free measures of one sweep: ``{"distance_mm": {pair: mm},
    "range_mm": {role: mm}}``; ``pos_mm`` (n, coils, 2) in any rigid frame (device frame
    is fine), ``valid`` (n, coils) bool. Coils without a valid sample are left out."""
    pos = np.asarray(pos_mm, float)
    ok = np.isfinite(pos).all(axis=2)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    idx = {}
    for j, r in enumerate(roles):
        if r not in SKIP_ROLES and r not in idx and ok[:, j].any():
            idx[r] = j
    dist, rng = {}, {}
    names = sorted(idx)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            m = ok[:, idx[a]] & ok[:, idx[b]]
            if m.any():
                d = np.hypot(*(pos[m, idx[a]] - pos[m, idx[b]]).T)
                dist[_pair(a, b)] = float(np.median(d))
    if "upper_incisor" in idx:
        ui = idx["upper_incisor"]
        for r, j in idx.items():
            if r in REFERENCE_ROLES:
                continue
            m = ok[:, j] & ok[:, ui]
            if m.sum() >= 10:
                d = np.hypot(*(pos[m, j] - pos[m, ui]).T)
                p5, p95 = np.percentile(d, [5, 95])
                rng[r] = float(p95 - p5)
    return {"distance_mm": dist, "range_mm": rng}


def _medians(features: dict, key: str, sweeps, min_sweeps: int) -> dict:
    values: dict = {}
    for s in sweeps:
        for k, v in features[s].get(key, {}).items():
            values.setdefault(k, []).append(v)
    return {k: (float(np.median(v)), len(v)) for k, v in values.items() if len(v) >= min_sweeps}


def check_session(features: dict, kinds: dict | None = None, options: dict | None = None) -> dict:
    """Verdicts of every sweep of ``features`` (``{sweep: sweep_features(...) plus optional
    "frame_px": [w, h]}``); ``kinds``: ``{sweep: kind}`` (ranges and non-reference pairs are
    compared among sweeps of the same kind: at rest the articulators do not move).

    Returns ``{"medians": {...}, "sweeps": {sweep: {"status": "ok" | "rejected" |
    "flagged", "reasons": [...], "warnings": [...], "video": reason or None}}}``.
    """
    from pipeline.config import section_options

    # thresholds: the config's ``consistency`` section, the schema's defaults filled in
    o = section_options("consistency", options)
    kinds = kinds or {}
    n_min = int(o["min_sweeps"])
    sweeps = sorted(features)
    all_dist = _medians(features, "distance_mm", sweeps, n_min)
    groups: dict = {}
    for s in sweeps:
        groups.setdefault(kinds.get(s, "pattern") == "pattern", []).append(s)
    by_kind = {g: (_medians(features, "distance_mm", ss, n_min),
                   _medians(features, "range_mm", ss, n_min)) for g, ss in groups.items()}
    sizes = [tuple(features[s]["frame_px"]) for s in sweeps if features[s].get("frame_px")]
    frame = max(set(sizes), key=sizes.count) if sizes else None
    ref = _pair(*REFERENCE_ROLES)
    out = {}
    for s in sweeps:
        f = features[s]
        dist, rng = f.get("distance_mm", {}), f.get("range_mm", {})
        reasons, warnings = [], []
        med_dist, med_rng = by_kind[kinds.get(s, "pattern") == "pattern"]
        if ref in dist and ref in all_dist:
            m, n = all_dist[ref]
            if abs(dist[ref] - m) > float(o["reference_tolerance_mm"]):
                reasons.append(
                    f"reference distance nose-upper_incisor {dist[ref]:.1f} mm, the session's "
                    f"median {m:.1f} mm over {n} sweeps (tolerance "
                    f"{float(o['reference_tolerance_mm']):g} mm): a reference coil swapped "
                    f"with another channel, a channel map of another session, or another unit")
        ratios = [dist[k] / all_dist[k][0] for k in dist if k in all_dist and all_dist[k][0] > 0
                  and dist[k] > 0]
        if len(ratios) >= 3:
            scale = math.exp(float(np.median(np.log(ratios))))
            fac = float(o["scale_factor"])
            if not 1.0 / fac <= scale <= fac:
                reasons.append(
                    f"coil-to-coil distances {scale:.2f} x the session's median (median "
                    f"ratio over {len(ratios)} coil pairs, expected 1/{fac:g} to {fac:g}): "
                    f"exported in another unit (e.g. 0.1 mm instead of 0.01 mm per count)?")
        pair_reasons, pair_warnings = [], []
        for k in sorted(dist):
            if k == ref:
                continue
            a, b = k.split("|")
            with_ref = a in REFERENCE_ROLES or b in REFERENCE_ROLES
            m, n = (all_dist if with_ref else med_dist).get(k, (None, 0))
            if m is None or m <= 0:
                continue
            pf, pt = (float(o["pair_factor"]), float(o["pair_tolerance_mm"])) if with_ref \
                else (float(o["other_pair_factor"]), float(o["other_pair_tolerance_mm"]))
            r = dist[k] / m
            if (r > pf or r < 1 / pf) and abs(dist[k] - m) > pt:
                msg = (f"distance {a}-{b} {dist[k]:.1f} mm, the session's median {m:.1f} mm "
                       f"over {n} sweeps (expected within x{pf:g} or {pt:g} mm)")
                (pair_reasons if with_ref else pair_warnings).append(msg)
        if pair_reasons:
            reasons.append(_summary(pair_reasons, "a reference coil on another channel?",
                                    bool(reasons)))
        if pair_warnings and not reasons:
            warnings.append(_summary(pair_warnings, "coils swapped?", False))
        # articulators move by different amounts in different patterns: the ranges are
        # compared together (their median ratio), as a movement scale of the sweep
        rf = float(o["range_factor"])
        rr = {role: rng[role] / med_rng[role][0] for role in rng
              if role in med_rng and med_rng[role][0] > 0.5}
        if len(rr) >= 2 and not reasons:
            scale = float(np.median(list(rr.values())))
            if not 1.0 / rf <= scale <= rf:
                shown = ", ".join(f"{role} {rng[role]:.1f} mm (median {med_rng[role][0]:.1f})"
                                  for role in sorted(rr))
                warnings.append(f"articulators move {scale:.2f} x as far as in the session's "
                                f"other {kinds.get(s, 'pattern')} sweeps (median ratio of the "
                                f"5-95 % ranges of their distance to the upper incisor, "
                                f"expected 1/{rf:g} to {rf:g}): {shown}")
        video = None
        if frame is not None and f.get("frame_px") and tuple(f["frame_px"]) != frame:
            w, h = f["frame_px"]
            video = (f"video frame {w}x{h} px, the session's videos are {frame[0]}x{frame[1]} "
                     f"px ({sizes.count(frame)} of {len(sizes)}): lip width in px would be on "
                     f"another scale")
        status = "rejected" if reasons else ("flagged" if warnings else "ok")
        out[s] = {"status": status, "reasons": reasons, "warnings": warnings, "video": video}
    return {"medians": {"distance_mm": {k: v[0] for k, v in all_dist.items()},
                        "frame_px": list(frame) if frame else None},
            "sweeps": out}


def _summary(found: list, hint: str, counted_only: bool) -> str:
    """One reason for several pair findings: the first ones, and how many more."""
    if counted_only:
        return f"{len(found)} coil pair(s) off the session's medians as well"
    more = f" (and {len(found) - SHOWN_PAIRS} more pairs)" if len(found) > SHOWN_PAIRS else ""
    return "; ".join(found[:SHOWN_PAIRS]) + more + f": {hint}"


def video_frame_size(path) -> list[int] | None:
    """(width, height) in px of a video file's frames, or None when it cannot be opened."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            return None
        w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    finally:
        cap.release()
    return [w, h] if w > 0 and h > 0 else None


def session_features(session) -> tuple[dict, dict, dict]:
    """``(features, kinds, skipped)`` of every sweep of a session, read from its raw files.
    A sweep that cannot be read is skipped with the reason (its ingest rejects it)."""
    from pipeline.errors import PipelineError
    from pipeline.io import read_session_sweep
    from pipeline.session import duplicate_of, resolve_inside, safe_sweep_id

    features, kinds, skipped = {}, {}, {}
    for entry in session.doc["sweeps"]:
        sid = safe_sweep_id(entry["id"])
        if duplicate_of(session, entry) is not None:
            skipped[sid] = "a duplicated entry"
            continue
        try:
            sw = read_session_sweep(session, entry)
        except PipelineError as e:
            skipped[sid] = str(e)
            continue
        f = sweep_features(sw.pos_mm, sw.roles, sw.valid)
        if entry.get("video"):
            try:
                video = resolve_inside(session.folder, entry["video"], "video", session.path)
            except PipelineError:
                video = None
            if video is not None and video.is_file():
                f["frame_px"] = video_frame_size(video)
        features[sid] = f
        kinds[sid] = entry.get("kind", "pattern")
    return features, kinds, skipped
