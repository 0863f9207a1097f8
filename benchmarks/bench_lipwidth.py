"""Lip width throughput on one core at 360x288: ``python benchmarks/bench_lipwidth.py``.

Frames are the real GRID clips (../shared/data/real/video/grid) when present, else a demo video.
Measures, single-threaded, frames per second of
- the bare model forward pass (cv2.dnn, the baseline: the cost nothing can avoid),
- the landmark tracker's per-frame cost (crop, forward pass, corner refinement),
- the colour fallback,
- writing the virtual speaker's demo video (goal >= 300 frames/s),
- the whole ``lipwidth`` step per sweep (decode, track, offset check, HDF5) on demo sweeps of
  2.2 s (55 frames, as in the workflow), each a job of a real fork server (the workflow's
  way): CPU s per sweep (goal <= 0.18 s with one thread) and real time factor, with one cv2
  thread and with cv2's default thread pool,
and prints each with its ratio to the baseline. Goal: tracker >= 200 frames/s/core.
The previous tracker (``pipeline/facemesh.py`` at ``--baseline-ref``, read from git: each
frame's refinement started from the last frame's answer, no lip-colour bound) is timed in the
same run on the same frames, the two taking turns in each round, and the new tracker's ratio
to it printed. The fixed pure-Python loop of ``bench_workflow.py`` is timed (CPU) before and
after: on a loaded or slow VM each figure is also printed scaled to the loop's usual pace.
The fork server is used only once it has run a probe job. ``--tracker-only``: the forward
pass and the trackers only. ``--profile``: where the tracker's CPU goes instead (the net, the
crop and input blob, the refinement's parts, the regularisation, the rest). Decoding is
outside the timed loops of the tracker (the same for every method).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from pipeline.video import decode_frames  # noqa: E402
from pipeline import facemesh  # noqa: E402
from pipeline.demo import videosynth  # noqa: E402
from pipeline.steps.fetch_model import ensure_model  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_workflow import machine_speed_s  # noqa: E402

GRID = ROOT.parent / "shared" / "data" / "real" / "video" / "grid"
#: the last commit with the history-dependent tracker
BASELINE_REF = "9c4b0bc"
SERVER_WAIT_S = 180.0
#: the pace loop's time at this machine's usual pace (docs: benchmarks/README.md)
USUAL_LOOP_S = 1.2


def load_previous_tracker(ref: str):
    """``pipeline/facemesh.py`` as of git ``ref``, imported as a separate module; None (and
    the reason) when git or the commit is not there."""
    import importlib.util

    try:
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{ref}:pipeline/facemesh.py"],
                             capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as e:
        return None, f"git show {ref}:pipeline/facemesh.py failed: {e}"
    tmp = Path(tempfile.mkdtemp()) / "facemesh_previous.py"
    tmp.write_text(src)
    spec = importlib.util.spec_from_file_location("facemesh_previous", tmp)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod, ""


def wait_for_server(sock: Path, server: subprocess.Popen, timeout_s: float = SERVER_WAIT_S):
    """Wait until the fork server at ``sock`` runs jobs; returns the seconds waited.

    The check is a job: ``python -m pipeline --help`` sent through the socket must come back
    with exit code 0 (the server accepted, forked and ran it). Until the socket is bound and
    listening the client gets no answer (``run_via_server`` returns None: nothing was
    started, so asking again is safe). RuntimeError with the reason when the server exits
    first, the probe job fails, or no answer comes within ``timeout_s`` (a busy machine took
    34 s to start the server)."""
    import stat

    from pipeline.jobserver.server import run_via_server

    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if server.poll() is not None:
            raise RuntimeError(f"fork server exited with code {server.returncode} before "
                               f"listening on {sock}")
        try:
            is_sock = stat.S_ISSOCK(os.stat(sock).st_mode)
        except FileNotFoundError:
            is_sock = False
        if is_sock:
            with _quiet():
                code = run_via_server(str(sock), ["--help"])
            if code == 0:
                return time.monotonic() - t0
            if code is not None:
                raise RuntimeError(f"fork server on {sock}: the probe job exited {code}")
        time.sleep(0.2)
    raise RuntimeError(f"fork server not answering on {sock} after {timeout_s:.0f} s")


class _quiet:
    """stdout and stderr (file descriptors 1 and 2, which a server job takes over) to
    /dev/null for the duration."""

    def __enter__(self):
        sys.stdout.flush()
        sys.stderr.flush()
        self.saved = {fd: os.dup(fd) for fd in (1, 2)}
        null = os.open(os.devnull, os.O_WRONLY)
        for fd in (1, 2):
            os.dup2(null, fd)
        os.close(null)
        return self

    def __exit__(self, *exc):
        for fd, dup in self.saved.items():
            os.dup2(dup, fd)
            os.close(dup)
        return False


def frames_of(path):
    return decode_frames(path)[0]


def loop_cpu_s() -> float:
    """CPU seconds of bench_workflow's fixed pure-Python loop: how slow this core is now
    (USUAL_LOOP_S at the machine's usual pace); CPU time like the figures it scales."""
    t0 = time.process_time()
    machine_speed_s()
    return time.process_time() - t0


def best_rates(fns: dict, n_frames: dict, repeats: int) -> dict:
    """Frames per CPU second of this process (one thread: per core) of each function, best
    of ``repeats`` rounds; the functions take turns in each round, so that a machine whose
    load changes slows them alike. CPU time, not wall time: other jobs do not count."""
    best = dict.fromkeys(fns, 0.0)
    for _ in range(repeats):
        for k, fn in fns.items():
            t0 = time.process_time()
            fn()
            best[k] = max(best[k], n_frames[k] / max(time.process_time() - t0, 1e-9))
    return best


def best_rate(fn, n_frames, repeats):
    """Frames per CPU second of this process (one thread: per core), best of ``repeats`` runs;
    CPU time, not wall time, so that other jobs on the machine do not count against it."""
    best = 0.0
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        best = max(best, n_frames / max(time.process_time() - t0, 1e-9))
    return best


#: the tracker's parts timed by --profile: (module function, label); a function the
#: tracker does not have is left out, and a part's CPU includes the parts it calls
PROFILE_PARTS = (
    ("track_frames", "whole tracker"),
    ("run_mesh", "mesh (crop, input blob, forward pass, points)"),
    ("_refine_frames", "corner refinement"),
    ("_refine_passes", "  dark-line searches"),
    ("_lip_colour_end", "  lip-colour end"),
    ("_onto_lip_line", "  lip-line height"),
    ("_bound_by_lip_colour", "  lip-colour bound"),
    ("regularise_corners", "offset regularisation"),
    ("colour_corners", "colour fallback"),
    ("detect_face", "face detection (cascade)"),
)


class _TimedNet:
    """The net, its forward passes' CPU time summed in ``cpu_s``."""

    def __init__(self, net):
        self.net, self.cpu_s = net, 0.0

    def setInput(self, blob):
        self.net.setInput(blob)

    def forward(self, *args):
        t0 = time.process_time()
        try:
            return self.net.forward(*args)
        finally:
            self.cpu_s += time.process_time() - t0


def profile_split(clips_frames, net, repeats: int = 2) -> dict:
    """CPU s per part of ``facemesh.track_frames`` over ``clips_frames`` (the least of
    ``repeats`` runs, each part from that run): PROFILE_PARTS by label and "forward pass".
    Each function is wrapped in the module for the duration (the tracker calls them by
    module name), so the figures carry a wrapper's cost (under 1 us a call)."""
    saved, acc = {}, {}

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                acc[name] = acc.get(name, 0.0) + time.process_time() - t0
        return wrapper

    best = None
    try:
        for name, _ in PROFILE_PARTS:
            if hasattr(facemesh, name):
                saved[name] = getattr(facemesh, name)
                setattr(facemesh, name, timed(name, saved[name]))
        for _ in range(repeats):
            acc.clear()
            tnet = _TimedNet(net) if net is not None else None  # None: the colour fallback
            for frames in clips_frames:
                facemesh.track_frames(frames, tnet)
            run = {label: acc.get(name, 0.0) for name, label in PROFILE_PARTS if name in saved}
            run["forward pass"] = tnet.cpu_s if tnet is not None else 0.0
            if best is None or run["whole tracker"] < best["whole tracker"]:
                best = run
    finally:
        for name, fn in saved.items():
            setattr(facemesh, name, fn)
    return best


def print_split(split: dict, n_frames: int, source: str):
    """One line per part of :func:`profile_split`'s answer: CPU s, share, ms per frame."""
    total = split["whole tracker"]
    print(f"where the tracker's CPU goes, {source}, {n_frames} frames: {total:.3f} s CPU, "
          f"{n_frames / total:.0f} frames/s/core with the first frames")
    rows = []
    for k, v in split.items():
        if k == "whole tracker" or k == "forward pass":
            continue
        if k.startswith("mesh ("):
            rows += [("forward pass", split["forward pass"]),
                     ("crop, input blob, points", v - split["forward pass"])]
            continue
        rows.append((k, v))
        if k == "corner refinement":
            inner = sum(x for j, x in split.items() if j.startswith("  "))
            rows.append(("  patch conversions and the rest", v - inner))
    top = sum(v for k, v in rows if not k.startswith("  "))
    rows.append(("the rest (mesh interpolation, bookkeeping)", total - top))
    for k, v in rows:
        print(f"  {k:44s} {v:7.3f} s {100 * v / total:5.1f} % {1e3 * v / n_frames:6.2f} ms/frame")


STEP_GOAL_S = 0.18
SWEEP_S = 2.2


def make_sweeps(folder: Path, n_sweeps: int, fps: float = 25.0):
    """Demo sweeps of SWEEP_S s: a virtual-speaker video each and a head-corrected sweep with
    the two lip coils (for the offset check); returns the session path and sweep files."""
    from pipeline.sweep import Sweep, write_sweep

    n = int(round(SWEEP_S * fps))
    t = np.arange(n) / fps
    entries, files = [], []
    for k in range(n_sweeps):
        # the step tests' movements (tests/test_lipwidth.py), phase-shifted per sweep
        lipw = np.clip(1.2 * np.sin(2 * np.pi * 0.6 * t + k), -1, 1)
        lipw[(t < 0.3) | (t > SWEEP_S - 0.3)] = 0.0  # rest at both ends
        ljawh = 0.4 + 0.4 * np.sin(2 * np.pi * 1.1 * t + 0.5 * k)
        liph = np.sin(2 * np.pi * 0.8 * t + k)
        videosynth.write_demo_video(folder / f"s{k}.avi", t, lipw, ljawh, liph, seed=k)
        fs_hz = 200.0
        ts = np.arange(0.0, SWEEP_S, 1 / fs_hz)
        ap_mm = 0.4 * np.interp(ts, t, videosynth.aperture_px(ljawh, liph))
        pos = np.zeros((ts.size, 4, 2))
        pos[:, 0] = [10.0, 5.0]
        pos[:, 2, 1] = 5.0 + ap_mm / 2
        pos[:, 3, 1] = 5.0 - ap_mm / 2
        sw = Sweep(pos, ["c1", "c2", "c3", "c4"], ["nose", "upper_incisor", "upper_lip",
                                                   "lower_lip"], fs_hz, name=f"s{k}",
                   speaker="bench")
        files.append(folder / "headcorrect" / f"s{k}.h5")
        write_sweep(files[-1], sw, "headcorrect")
        entries.append({"id": f"s{k}", "file": f"s{k}.pos", "pattern": "p-a",
                        "video": f"s{k}.avi"})
    doc = {"speaker": "bench", "format": "pos", "channels": {"1": "nose"},
           "video": {"fps": fps, "offset_s": 0.0}, "sweeps": entries}
    session = folder / "session.yaml"
    session.write_text(json.dumps(doc))  # JSON is YAML
    return session, files, n


def step_cpu_per_sweep(session, files, model, out_dir: Path, threads: int | None,
                       repeats: int) -> list:
    """CPU s of each lipwidth job run by a fork server (the workflow's), ``threads`` cv2
    threads in it (None: OpenCV's default pool)."""
    from pipeline.jobserver.server import run_via_server

    sock = out_dir / f"server{threads}.sock"
    times = out_dir / f"times{threads}.jsonl"
    pin = f"import cv2; cv2.setNumThreads({threads}); " if threads else ""
    code = (f"{pin}from pipeline.jobserver.server import serve; "
            f"from pipeline.jobserver.app import PipelineApp; "
            f"serve({str(sock)!r}, PipelineApp(), {os.getpid()}, 600.0)")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    server = subprocess.Popen([sys.executable, "-c", code], cwd=str(ROOT), env=env)
    try:
        wait_for_server(sock, server)
        os.environ["MASSY_JOB_TIMES"] = str(times)
        with _quiet():  # the jobs' logs
            for _ in range(repeats):
                for k, f in enumerate(files):
                    code = run_via_server(str(sock), [
                        "lipwidth", "--session", str(session), "--sweep", f"s{k}",
                        "--sweep-file", str(f), "--model", str(model), "--out",
                        str(out_dir / f"lw{k}.h5")])
                    if code is None:
                        raise RuntimeError(f"no answer from the fork server on {sock} for "
                                           f"job s{k}")
                    if code != 0:
                        raise RuntimeError(f"lipwidth job s{k} exited {code}")
    finally:
        os.environ.pop("MASSY_JOB_TIMES", None)
        server.terminate()
        server.wait()
    return [json.loads(line)["cpu_s"] for line in times.read_text().splitlines()]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--model", type=Path, default=ROOT / "resources" / "face_landmark.tflite")
    ap.add_argument("--sweeps", type=int, default=5, help="demo sweeps for the step figure")
    ap.add_argument("--baseline-ref", default=BASELINE_REF,
                    help="git commit of the previous tracker to time in the same run")
    ap.add_argument("--tracker-only", action="store_true",
                    help="time the forward pass and the two trackers only")
    ap.add_argument("--profile", action="store_true",
                    help="print where the tracker's CPU goes (GRID clips and a demo video)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    model = ensure_model(args.model)
    net = facemesh.load_net(model)

    clips = sorted(GRID.glob("*.mpg")) if GRID.is_dir() else []
    if clips:
        clips_frames = [frames_of(p) for p in clips]
        source = f"{len(clips)} GRID clips"
    else:
        t = np.arange(150) / 25.0
        with tempfile.TemporaryDirectory() as tmp:
            videosynth.write_demo_video(Path(tmp) / "d.avi", t, np.sin(t),
                                        0.5 + 0.5 * np.sin(2 * t), np.sin(3 * t))
            clips_frames = [frames_of(Path(tmp) / "d.avi")]
        source = "a demo video"
    n = sum(len(f) for f in clips_frames)
    h, w = clips_frames[0][0].shape[:2]
    if args.profile:
        print(f"pace loop {loop_cpu_s():.2f} s CPU ({USUAL_LOOP_S} s at the usual pace)")
        print_split(profile_split(clips_frames, net, args.repeats), n, source)
        t = np.arange(150) / 25.0
        with tempfile.TemporaryDirectory() as tmp:
            videosynth.write_demo_video(Path(tmp) / "d.avi", t, np.sin(t),
                                        0.5 + 0.5 * np.sin(2 * t), np.sin(3 * t))
            demo = frames_of(Path(tmp) / "d.avi")
        print_split(profile_split([demo], net, args.repeats), len(demo), "a demo video")
        return 0
    print(f"{n} frames of {w}x{h} from {source}, 1 thread, CPU time, best of {args.repeats}")

    # baseline: forward pass alone, on crops from a tracked run
    tracked = [facemesh.track_frames(f, net) for f in clips_frames]
    blobs = []
    for fr_list in clips_frames:
        res = facemesh.track_frames(fr_list[:1], net)
        c = res["corners_mesh_px"][0]
        roi = (float(c[:, 0].mean()), float(c[:, 1].mean()) - 0.25 * w / 3, w / 2.0)
        for fr in fr_list:
            m = facemesh.crop_matrix(*roi)
            crop = cv2.warpAffine(cv2.cvtColor(fr, cv2.COLOR_BGR2RGB), m, (192, 192))
            blobs.append(crop.astype(np.float32).transpose(2, 0, 1)[None] / 255.0)

    def forward_only():
        for b in blobs:
            net.setInput(b)
            net.forward(["conv2d_21", "conv2d_31"])

    previous, why = load_previous_tracker(args.baseline_ref)
    mods = {"new": facemesh, **({"previous": previous} if previous is not None else {})}
    n_clips = len(clips_frames)
    fns, counts = {}, {}
    for name, mod in mods.items():
        fns[name] = lambda mod=mod: [mod.track_frames(f, net) for f in clips_frames]
        fns[name + " first"] = lambda mod=mod: [mod.track_frames(f[:1], net)
                                                for f in clips_frames]
        counts[name], counts[name + " first"] = n, n_clips

    def colour():
        for f, tr in zip(clips_frames, tracked):
            c = tr["corners_mesh_px"][0]
            wd = float(np.hypot(*(c[1] - c[0])))
            box = (c[0, 0] - wd, c[0, 1] - 2.4 * wd, 3 * wd, 3 * wd)
            for fr in f:
                facemesh.colour_corners(fr, box)

    loops = [loop_cpu_s()]
    base = best_rate(forward_only, n, args.repeats)
    rates = best_rates(fns, counts, args.repeats)
    loops.append(loop_cpu_s())

    def per_frame(name):
        """Frames/s/core per frame: whole clips minus their first frames (face detection,
        crop settling)."""
        return 1.0 / ((n / rates[name] - n_clips / rates[name + " first"]) / (n - n_clips))

    trk, trk_pf = rates["new"], per_frame("new")
    prev_pf = per_frame("previous") if previous is not None else float("nan")
    runs = sum(int(r["mesh_run"].sum()) for r in tracked)
    scale = float(np.mean(loops)) / USUAL_LOOP_S
    print(f"pace loop {loops[0]:.2f} s CPU before the tracker timings, {loops[1]:.2f} s after "
          f"({USUAL_LOOP_S} s at the usual pace): this core runs {scale:.1f}x slower; the "
          f"'usual pace' column is the figure x {scale:.1f}")
    print(f"the net ran on {runs} of {n} frames (mesh_every {facemesh.MESH_EVERY})")
    print(f"{'what':38s} {'frames/s/core':>14s} {'usual pace':>10s} {'x baseline':>10s}  goal")
    print(f"{'model forward pass only (baseline)':38s} {base:14.0f} {base * scale:10.0f}"
          f" {1.0:10.2f}")
    print(f"{'tracker per frame (crop+mesh+refine)':38s} {trk_pf:14.0f} {trk_pf * scale:10.0f}"
          f" {trk_pf / base:10.2f}  >= 200: {'met' if trk_pf >= 200 else 'NOT met'} as "
          f"measured, {'met' if trk_pf * scale >= 200 else 'NOT met'} at the usual pace")
    print(f"{'tracker, whole clips (with detection)':38s} {trk:14.0f} {trk * scale:10.0f}"
          f" {trk / base:10.2f}")
    if previous is not None:
        print(f"{'previous tracker per frame (' + args.baseline_ref + ')':38s} {prev_pf:14.0f}"
              f" {prev_pf * scale:10.0f} {prev_pf / base:10.2f}")
        print(f"{'tracker / previous tracker':38s} {trk_pf / prev_pf:14.2f}")
    else:
        print(f"previous tracker not timed: {why}")
    if args.tracker_only:
        return 0
    loops = [loop_cpu_s()]
    col = best_rate(colour, n, args.repeats)
    nd = 250
    t = np.arange(nd) / 25.0
    with tempfile.TemporaryDirectory() as tmp:
        videosynth.base_face()  # cached face, once per process as in the simulator
        syn = best_rate(lambda: videosynth.write_demo_video(
            Path(tmp) / "d.avi", t, np.sin(t), 0.5 + 0.5 * np.sin(2 * t), np.sin(3 * t)),
            nd, args.repeats)

    with tempfile.TemporaryDirectory() as tmp:
        session, files, n_step = make_sweeps(Path(tmp), args.sweeps)
        step = {th: np.median(step_cpu_per_sweep(session, files, model, Path(tmp), th,
                                                 args.repeats))
                for th in (1, None)}
    loops.append(loop_cpu_s())
    scale = float(np.mean(loops)) / USUAL_LOOP_S

    print(f"\npace loop {loops[0]:.2f} s CPU before the figures below, {loops[1]:.2f} s after:"
          f" x {scale:.1f} to the usual pace")
    print(f"{'colour fallback':38s} {col:14.0f} {col * scale:10.0f} {col / base:10.2f}")
    print(f"{'demo video writing (videosynth)':38s} {syn:14.0f} {syn * scale:10.0f}"
          f" {syn / base:10.2f}  >= 300: {'met' if syn >= 300 else 'NOT met'} as measured, "
          f"{'met' if syn * scale >= 300 else 'NOT met'} at the usual pace")
    print(f"\nlipwidth step per sweep ({args.sweeps} demo sweeps of {SWEEP_S} s, {n_step} frames,"
          f" fork-server jobs, median of {args.sweeps * args.repeats})")
    print(f"{'cv2 threads':38s} {'CPU s/sweep':>11s} {'usual pace':>10s} {'ms/frame':>9s}"
          f" {'x real time':>11s} {'x baseline':>10s}  goal")
    for th, cpu in step.items():
        label = "1 (goal)" if th else "OpenCV default pool"
        rate = n_step / cpu
        goal = (f"  <= {STEP_GOAL_S}: {'met' if cpu <= STEP_GOAL_S else 'NOT met'} as measured,"
                f" {'met' if cpu / scale <= STEP_GOAL_S else 'NOT met'} at the usual pace"
                if th else "")
        print(f"{label:38s} {cpu:11.3f} {cpu / scale:10.3f} {cpu / n_step * 1e3:9.2f}"
              f" {SWEEP_S / cpu:11.1f} {rate / base:10.2f}{goal}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
