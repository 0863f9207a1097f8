"""MASSY's face module learnt from the speaker's recordings: neutral shape plus six displacers.

The seed's face (section 2.5) deforms a neutral head by one displacer per motion parameter: the
displacement of every vertex from the neutral face to the face at that articulator's maximum,
combined linearly. Here the displacers are estimated, not drawn by hand. For each point (a
face-mesh landmark of the frontal video, or a coil of the midsagittal data) the positions of
all usable frames are regressed on the six normalised parameter values of the same frames by
linear least squares,

    x(frame) = neutral + sum_p (v_p(frame) - NEUTRAL_p) * displacer_p,

so ``neutral`` is the point at the neutral value of every parameter, and ``displacer_p`` is the
displacement per unit of parameter p (its range's maximum is 1 unit away from neutral for all
six parameters). The fit's residual per point (RMS of the Euclidean error over the frames) says
how much of that point's movement six straight lines cannot explain.

Frontal: the mesh of each frame is first brought onto a reference upper face, the mean mesh
of the first sweep with a mesh (a similarity transform fitted to landmarks the mouth and jaw
do not move: forehead, nose bridge, eye corners, smoothed over 2 s), so head movement in front
of the camera is not taken for articulation. The mean, not one frame: a single frame's mesh is
shifted by up to a pixel with its mouth's shape, and that shift would move the whole model.
The mesh keeps the mouth close to its average shape and reports only about half of a real
width change (``pipeline.facemesh``); the two mouth-corner landmarks are therefore replaced by
the lip-width step's refined corners in the frames where those are valid.

Midsagittal: every coil except the reference coils (nose, upper incisor) in the head frame (mm,
upper incisor at the origin), at ``MIDSAGITTAL_STEP`` samples' spacing. The palate line of the
side view is not measured by a coil: it is the upper envelope of the tongue coils over the
corpus (the tongue touches the palate in the alveolar, palatal and velar closures), drawn
``PALATE_MARGIN_MM`` above it.

The fit is refined once without each point's outlying frames (tracking glitches).
A parameter that never varies in the data (LipW without video, LLipR without labiodentals) is
left out of the regression: its displacer is zero and marked not estimable.

Pure functions on numpy arrays; the face-model step does the I/O.
"""

from __future__ import annotations

import numpy as np

from pipeline.inventory import NEUTRAL, PARAMETERS

FORMAT = "massy-face-model"
N_LANDMARKS = 468
#: landmarks of MediaPipe's face mesh (its fixed vertex numbering)
CORNER_LEFT, CORNER_RIGHT = 61, 291
LIPS_OUTER = (61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291, 409, 270, 269, 267, 0, 37, 39,
              40, 185)
LIPS_INNER = (78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308, 415, 310, 311, 312, 13, 82, 81,
              80, 191)
EYE_RIGHT = (33, 7, 163, 144, 145, 153, 154, 155, 133, 173, 157, 158, 159, 160, 161, 246)
EYE_LEFT = (263, 249, 390, 373, 374, 380, 381, 382, 362, 398, 384, 385, 386, 387, 388, 466)
FACE_OVAL = (10, 338, 297, 332, 284, 251, 389, 356, 454, 323, 361, 288, 397, 365, 379, 378, 400,
             377, 152, 148, 176, 149, 150, 136, 172, 58, 132, 93, 234, 127, 162, 21, 54, 103, 67,
             109)
#: upper-face landmarks for the head-pose alignment: forehead, nose bridge, eye corners
RIGID = (10, 151, 9, 8, 168, 6, 197, 195, 109, 67, 103, 338, 297, 332, 33, 133, 362, 263, 70,
         300, 107, 336)
#: coils of the side view (those a session has, in this order)
SIDE_ROLES = ("upper_lip", "lower_lip", "jaw", "lower_incisor", "tongue_tip", "tongue_blade",
              "tongue_dorsum", "velum", "chin")
MIDSAGITTAL_STEP = 4            # every 4th EMA sample (50 Hz at 200 Hz) enters the fit
PALATE_MARGIN_MM = 1.0
TONGUE_ROLES = ("tongue_tip", "tongue_blade", "tongue_dorsum")
MIN_FRAMES = 10                 # fewer usable frames: no fit
ALIGN_WINDOW_FRAMES = 50        # the head-pose alignment is smoothed over 2 s at 25 fps
OUTLIER_MADS = 4.0              # a point's frame farther than this from its fit is refitted out


# ---------------------------------------------------------------------------------------------
# the regression


def fit_displacers(positions, values, params=PARAMETERS, min_frames: int = MIN_FRAMES,
                   robust: bool = True) -> dict:
    """Neutral points and displacers of ``positions`` (n_frames, k, d) on ``values``
    (n_frames, len(params)) normalised parameter values, by linear least squares per point.

    A frame enters a point's fit when the point and every estimable parameter are finite in it.
    A parameter is estimable when it varies (std > 1e-6) over the frames where it is finite.
    ``robust``: a point's frames farther from the fit than ``OUTLIER_MADS`` robust standard
    deviations above the median distance are left out of that point's second solve (and of
    its residual; ``n_outliers`` counts them).
    Returns ``neutral`` (k, d), ``displacers`` (P, k, d), ``residual_rms`` (k,) (RMS over the
    frames of the Euclidean error, units of ``positions``), ``motion_rms`` (k,) (RMS distance
    from the point's mean: how much it moves at all), ``n_frames`` (k,), ``estimable`` (P,).
    """
    Y = np.asarray(positions, dtype=float)
    V = np.asarray(values, dtype=float)
    n, k, d = Y.shape
    if V.shape != (n, len(params)):
        raise ValueError(f"values: expected ({n}, {len(params)}), found {V.shape}")
    est = np.array([np.isfinite(V[:, j]).sum() >= min_frames
                    and np.nanstd(V[:, j]) > 1e-6 for j in range(len(params))], dtype=bool)
    neutral_v = np.array([NEUTRAL[p] for p in params])
    X = np.column_stack([np.ones(n), (V - neutral_v)[:, est]])
    row_ok = np.isfinite(X).all(axis=1)
    pt_ok = np.isfinite(Y).all(axis=2) & row_ok[:, None]  # (n, k)
    out_neutral = np.full((k, d), np.nan)
    out_disp = np.zeros((len(params), k, d))
    res = np.full(k, np.nan)
    motion = np.full(k, np.nan)
    counts = pt_ok.sum(axis=0)
    dropped = np.zeros(k, dtype=int)
    # points seen in the same frames share one solve (the mesh: all or none per frame)
    patterns: dict = {}
    for j in range(k):
        if counts[j] >= max(min_frames, X.shape[1] + 1):
            patterns.setdefault(pt_ok[:, j].tobytes(), []).append(j)
    for key, cols in patterns.items():
        rows = np.frombuffer(key, dtype=bool)
        Xs = X[rows]
        Ys = Y[rows][:, cols, :].reshape(int(rows.sum()), -1)
        coef, *_ = np.linalg.lstsq(Xs, Ys, rcond=None)
        err = (Ys - Xs @ coef).reshape(-1, len(cols), d)
        if robust:
            # a frame the tracker got wrong for a point (a corner refined onto a crease) would
            # pull that point's fit: drop it for that point, and solve once more
            dist = np.sqrt((err ** 2).sum(axis=2))
            med = np.median(dist, axis=0)
            mad = 1.4826 * np.median(np.abs(dist - med), axis=0)
            bad = dist > med + OUTLIER_MADS * np.maximum(mad, 0.05)
            dropped[cols] = bad.sum(axis=0)
            for c in np.flatnonzero(bad.any(axis=0)):
                keep = ~bad[:, c]
                if keep.sum() > X.shape[1]:
                    sl = slice(c * d, (c + 1) * d)
                    coef[:, sl] = np.linalg.lstsq(Xs[keep], Ys[keep, sl], rcond=None)[0]
            err = (Ys - Xs @ coef).reshape(-1, len(cols), d)
            err = np.where(bad[..., None], np.nan, err)
        res[cols] = np.sqrt(np.nanmean((err ** 2).sum(axis=2), axis=0))
        dev = Ys.reshape(-1, len(cols), d) - Ys.reshape(-1, len(cols), d).mean(axis=0)
        motion[cols] = np.sqrt((dev ** 2).sum(axis=2).mean(axis=0))
        coef = coef.reshape(X.shape[1], len(cols), d)
        out_neutral[cols] = coef[0]
        out_disp[np.flatnonzero(est)[:, None], np.array(cols)[None, :]] = coef[1:]
    return {"neutral": out_neutral, "displacers": out_disp, "residual_rms": res,
            "motion_rms": motion, "n_frames": counts, "n_outliers": dropped, "estimable": est}


def apply_displacers(neutral, displacers, values, params=PARAMETERS) -> np.ndarray:
    """Points (n_frames, k, d) of parameter values (n_frames, P): the linear combination."""
    V = np.atleast_2d(np.asarray(values, dtype=float)) - np.array([NEUTRAL[p] for p in params])
    V = np.nan_to_num(V)
    return np.asarray(neutral)[None] + np.einsum("np,pkd->nkd", V, np.asarray(displacers))


# ---------------------------------------------------------------------------------------------
# frontal points


def similarity_to(src, dst):
    """Scale s, rotation R (2x2) and translation t with s R src + t ~ dst (least squares,
    Umeyama) for (m, 2) point sets."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    a, b = src - mu_s, dst - mu_d
    cov = b.T @ a / len(src)
    U, S, Vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(U @ Vt)) or 1.0
    D = np.diag([1.0, sign])
    R = U @ D @ Vt
    var = (a ** 2).sum() / len(src)
    s = float(np.trace(np.diag(S) @ D) / var) if var > 0 else 1.0
    return s, R, mu_d - s * R @ mu_s


def align_frames(landmarks_px, reference_px=None, rigid=RIGID,
                 window_frames: int = ALIGN_WINDOW_FRAMES) -> np.ndarray:
    """Each frame's mesh (n, 468, 2, frames in time order) moved onto ``reference_px``
    (468, 2; default the first complete frame) by the similarity fitted to the ``rigid``
    landmarks, its scale, angle and shift smoothed over ``window_frames`` (moving mean).

    The smoothing is why: the mesh as a whole shifts by up to a pixel with the shape of the
    mouth (its crop follows the face's extent), while the refined mouth corners are measured
    in the image and do not; a per-frame alignment would carry that shift onto them. Head
    movement in front of the camera is slow beside it. NaN frames stay NaN."""
    from scipy.ndimage import uniform_filter1d

    L = np.asarray(landmarks_px, dtype=float)
    out = np.full_like(L, np.nan)
    ok = np.flatnonzero(np.isfinite(L).all(axis=(1, 2)))
    if not ok.size:
        return out
    ref = L[ok[0]] if reference_px is None else np.asarray(reference_px, float)
    idx = list(rigid)
    par = []
    for i in ok:
        s, R, t = similarity_to(L[i, idx], ref[idx])
        par.append([s, np.arctan2(R[1, 0], R[0, 0]), t[0], t[1]])
    par = np.array(par)
    if window_frames > 1 and len(par) > 1:
        par = uniform_filter1d(par, min(int(window_frames), len(par)), axis=0, mode="nearest")
    for i, (s, a, tx, ty) in zip(ok, par):
        c, si = np.cos(a), np.sin(a)
        out[i] = s * L[i] @ np.array([[c, -si], [si, c]]).T + [tx, ty]
    return out


def frontal_points(landmarks_px, corners_px=None, corners_valid=None) -> np.ndarray:
    """The mesh per frame with the mouth corners replaced by the refined ones where valid."""
    L = np.array(landmarks_px, dtype=float, copy=True)
    if corners_px is not None:
        c = np.asarray(corners_px, dtype=float)
        ok = np.isfinite(c).all(axis=(1, 2)) & np.isfinite(L).all(axis=(1, 2))
        if corners_valid is not None:
            ok &= np.asarray(corners_valid, dtype=bool)
        L[ok, CORNER_LEFT] = c[ok, 0]
        L[ok, CORNER_RIGHT] = c[ok, 1]
    return L


def interpolate_values(t_src_s, values_src, t_dst_s) -> np.ndarray:
    """Parameter values (n_src, P) at other times (linear), NaN where the source is NaN on
    either side or the time lies outside it."""
    t_src = np.asarray(t_src_s, float)
    V = np.asarray(values_src, float)
    t = np.asarray(t_dst_s, float)
    out = np.full((t.size, V.shape[1]), np.nan)
    inside = (t >= t_src[0]) & (t <= t_src[-1])
    for j in range(V.shape[1]):
        ok = np.isfinite(V[:, j])
        if ok.sum() < 2:
            continue
        v = np.interp(t, t_src, np.where(ok, V[:, j], 0.0))
        # a destination time next to a NaN source sample is NaN
        bad = np.interp(t, t_src, (~ok).astype(float)) > 0
        out[:, j] = np.where(inside & ~bad, v, np.nan)
    return out


# ---------------------------------------------------------------------------------------------
# mesh tessellation and palate


def tessellate(neutral_px) -> np.ndarray:
    """Triangles (m, 3) of the neutral mesh: Delaunay triangulation of its 468 points (scipy),
    without the triangles inside the mouth opening and the eyes (all three corners on the
    inner-lip or an eye contour), which the renderer draws itself."""
    from scipy.spatial import Delaunay

    P = np.asarray(neutral_px, dtype=float)
    tri = Delaunay(P).simplices
    holes = [set(LIPS_INNER), set(EYE_LEFT), set(EYE_RIGHT)]
    keep = [not any(all(int(v) in h for v in t) for h in holes) for t in tri]
    tri = tri[np.array(keep, dtype=bool)]
    # the hull of the points closes concave outlines with long slivers outside the face oval
    oval = set(FACE_OVAL)
    edge = np.max(np.linalg.norm(P[tri] - P[np.roll(tri, 1, axis=1)], axis=2), axis=1)
    med = np.median(edge)
    sliver = np.array([all(int(v) in oval for v in t) for t in tri]) & (edge > 3 * med)
    return tri[~sliver].astype(np.int32)


def palate_line(tongue_xy_mm, margin_mm: float = PALATE_MARGIN_MM) -> np.ndarray:
    """Palate contour (m, 2) mm, back to front, from tongue coil positions (x, y): the upper
    convex hull of all of them (the vault arches over every position the tongue reaches),
    ``margin_mm`` higher, then on to the upper incisor at the origin. Empty (0, 2) with fewer
    than 20 positions."""
    from scipy.spatial import ConvexHull

    P = np.asarray(tongue_xy_mm, dtype=float).reshape(-1, 2)
    P = P[np.isfinite(P).all(axis=1)]
    if len(P) < 20:
        return np.zeros((0, 2))
    # the hull of a few thousand points: thin them on a 0.25 mm grid first
    P = np.unique(np.round(P * 4.0) / 4.0, axis=0)
    try:
        hull = P[ConvexHull(P).vertices]
    except Exception:  # all points on a line (scipy's QhullError): no vault to draw
        return np.zeros((0, 2))
    # the upper chain: hull vertices above the line from the backmost to the frontmost point
    a, b = hull[np.argmin(hull[:, 0])], hull[np.argmax(hull[:, 0])]
    side = (b[0] - a[0]) * (hull[:, 1] - a[1]) - (b[1] - a[1]) * (hull[:, 0] - a[0])
    upper = hull[(side >= 0)]
    upper = upper[np.argsort(upper[:, 0])] + [0.0, margin_mm]
    # the hull's back wall (the dorsum going up and down) is not palate: start at the highest
    # point of the back half
    back = np.flatnonzero(upper[:, 0] <= np.median(upper[:, 0]))
    upper = upper[int(back[np.argmax(upper[back, 1])]):]
    if upper[-1, 0] < 0:
        upper = np.vstack([upper, [0.0, 0.0]])
    return upper


# ---------------------------------------------------------------------------------------------
# the file


def save_face_model(path, model: dict) -> None:
    """Write a face model (as :func:`load_face_model` returns it) atomically to HDF5."""
    import json

    import h5py

    from pipeline.atomic import atomic_path

    with atomic_path(path, suffix=".tmp.h5") as tmp:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["format"] = FORMAT
            f.attrs["speaker"] = model.get("speaker", "")
            f.attrs["parameters"] = json.dumps(list(model.get("parameters", PARAMETERS)))
            f.attrs["info_json"] = json.dumps(model.get("info", {}), sort_keys=True, default=str)
            f.attrs["frontal_reason"] = model.get("frontal_reason", "")
            for part in ("frontal", "midsagittal"):
                sub = model.get(part)
                if sub is None:
                    continue
                g = f.create_group(part)
                for k, v in sub.items():
                    if k == "attrs":
                        g.attrs["attrs_json"] = json.dumps(v, sort_keys=True, default=str)
                    elif isinstance(v, (list, tuple)) and v and isinstance(v[0], str):
                        g.create_dataset(k, data=np.array(v, dtype=h5py.string_dtype()))
                    else:
                        g.create_dataset(k, data=np.asarray(v))


def load_face_model(path) -> dict:
    """A face model file: ``speaker``, ``parameters``, ``frontal`` (None without video) and
    ``midsagittal`` (None without articulator coils), each a dict of arrays plus ``attrs``."""
    import json

    import h5py

    from pipeline.errors import InputError

    try:
        f = h5py.File(path, "r")
    except (OSError, FileNotFoundError) as e:
        raise InputError(path, "file", "a face_model.h5", str(e)) from None
    with f:
        fmt = f.attrs.get("format", "")
        if fmt != FORMAT:
            raise InputError(path, "attribute format", repr(FORMAT), repr(fmt))
        out = {"speaker": str(f.attrs.get("speaker", "")),
               "parameters": tuple(json.loads(f.attrs["parameters"])),
               "info": json.loads(f.attrs.get("info_json", "{}")),
               "frontal_reason": str(f.attrs.get("frontal_reason", ""))}
        for part in ("frontal", "midsagittal"):
            if part not in f:
                out[part] = None
                continue
            g = f[part]
            sub = {"attrs": json.loads(g.attrs.get("attrs_json", "{}"))}
            for k, d in g.items():
                v = d[()]
                if d.dtype.kind in "OS":
                    v = [x.decode() if isinstance(x, bytes) else str(x) for x in v]
                sub[k] = v
            out[part] = sub
    if tuple(out["parameters"]) != tuple(PARAMETERS):
        raise InputError(path, "attribute parameters", repr(list(PARAMETERS)),
                         repr(list(out["parameters"])))
    return out


# ---------------------------------------------------------------------------------------------
# the model of a speaker


def build_frontal(sets: list[dict], params=PARAMETERS) -> dict | None:
    """The frontal part from per-sweep ``{"landmarks_px" (n,468,2), "corners_px" (n,2,2),
    "valid" (n,), "values" (n,P)}`` (parameter values at the frame times). None when fewer
    than ``MIN_FRAMES`` frames have a mesh."""
    pts, vals, ref = [], [], None
    for s in sets:
        L = frontal_points(s["landmarks_px"], s.get("corners_px"), s.get("valid"))
        ok = np.isfinite(L).all(axis=(1, 2))
        if not ok.any():
            continue
        if ref is None:
            # the mean face of the first sweep: the mesh's own per-frame shift averages out,
            # so the model's coordinates are the image's of that sweep (a steady head)
            ref = L[ok].mean(axis=0)
        pts.append(align_frames(L, ref))
        vals.append(np.asarray(s["values"], float))
    if not pts:
        return None
    Y, V = np.concatenate(pts), np.concatenate(vals)
    if np.isfinite(Y).all(axis=(1, 2)).sum() < MIN_FRAMES:
        return None
    fit = fit_displacers(Y, V, params)
    if not np.isfinite(fit["neutral"]).all():
        return None
    return {"neutral_px": fit["neutral"], "displacers_px": fit["displacers"],
            "residual_px": fit["residual_rms"], "motion_px": fit["motion_rms"],
            "n_frames": fit["n_frames"], "n_outliers": fit["n_outliers"],
            "estimable": fit["estimable"].astype(np.uint8), "triangles": tessellate(fit["neutral"]),
            "attrs": {"n_sweeps": len(pts), "n_frames_total": int(len(Y)),
                      "units": "px of the speaker's video, aligned on the upper face"}}


def build_midsagittal(sets: list[dict], params=PARAMETERS) -> dict | None:
    """The side view from per-sweep ``{"roles": [...], "pos_mm" (n,c,2), "values" (n,P),
    "nose_mm" (2,) or None}`` (head frame, values at the same samples). None without any
    side-view coil."""
    roles = [r for r in SIDE_ROLES if any(r in s["roles"] for s in sets)]
    if not roles:
        return None
    pts, vals, tongue, noses = [], [], [], []
    for s in sets:
        P = np.full((len(s["pos_mm"]), len(roles), 2), np.nan)
        for j, r in enumerate(roles):
            if r in s["roles"]:
                P[:, j] = s["pos_mm"][:, s["roles"].index(r)]
        tongue.append(P[:, [j for j, r in enumerate(roles) if r in TONGUE_ROLES]].reshape(-1, 2))
        pts.append(P[::MIDSAGITTAL_STEP])
        vals.append(np.asarray(s["values"], float)[::MIDSAGITTAL_STEP])
        if s.get("nose_mm") is not None:
            noses.append(s["nose_mm"])
    fit = fit_displacers(np.concatenate(pts), np.concatenate(vals), params)
    keep = np.isfinite(fit["neutral"]).all(axis=1)  # coils with too few usable samples go
    if not keep.any():
        return None
    roles = [r for r, k in zip(roles, keep) if k]
    fit = {k: (v[:, keep] if k == "displacers" else v[keep] if k != "estimable" else v)
           for k, v in fit.items()}
    nose = np.nanmedian(np.array(noses), axis=0) if noses else np.array([np.nan, np.nan])
    return {"roles": roles, "neutral_mm": fit["neutral"], "displacers_mm": fit["displacers"],
            "residual_mm": fit["residual_rms"], "motion_mm": fit["motion_rms"],
            "n_samples": fit["n_frames"], "n_outliers": fit["n_outliers"], "estimable": fit["estimable"].astype(np.uint8),
            "palate_mm": palate_line(np.concatenate(tongue)), "nose_mm": nose,
            "attrs": {"n_sweeps": len(pts), "sample_step": MIDSAGITTAL_STEP,
                      "units": "mm, head frame (upper incisor at the origin)"}}
