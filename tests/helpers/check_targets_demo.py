"""Check the targets stages on the virtual speaker: the pattern database against the truth.

    python tests/helpers/check_targets_demo.py [--patterns p-a,t-i,...] [--no-labels] [--video]
                                            [--workdir DIR] [--threads N]

Simulates the demo corpus (all 135 patterns unless ``--patterns``), runs every per-sweep step
in-process (ingest, headcorrect, [lipwidth], segment, parameters, targets) and the aggregates
(normalise, pattern-db), then prints per parameter the RMSE of the database's P(C|V), P(V|C)
against ground_truth.h5, which visemes have LLipR > 0, and (without labels) how often the
automatic segmentation found the third syllable's consonant and vowel. Also used by
tests/test_patterns.py on a small fixture.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

EMA_PARAMS = ("LJawH", "LipH", "TongueTipH", "TongueBackH", "LLipR")


def _main(argv):
    from pipeline.cli import main

    rc = main([str(a) for a in argv])
    if rc != 0:
        raise RuntimeError(f"step failed ({rc}): {' '.join(map(str, argv))}")


def _one_sweep(job):
    """ingest -> headcorrect -> lipwidth (or missing) -> segment -> parameters -> targets."""
    from pipeline.sweep import write_rejected

    session, sid, d, video, opts = job
    model = opts.get("model", d / "face_landmark.tflite")
    seg_opts = json.dumps({"auto_when_unlabelled": True})
    tgt_opts = json.dumps({"syllable": 3, "velocity_smoothing_s": 0.02})
    ing = d / "ingest" / f"{sid}.h5"
    hc = d / "headcorrect" / f"{sid}.h5"
    lw = d / "lipwidth" / f"{sid}.h5"
    _main(["headcorrect", "--sweep-file", ing, "--reference", d / "reference.json", "--out", hc,
           "--qc", d / "headcorrect" / f"{sid}.qc.json", "--options", "{}"])
    if opts.get("lipw_truth"):
        _truth_lipwidth(opts["lipw_truth"], sid, lw)
    elif video:
        _main(["lipwidth", "--session", session, "--sweep", sid, "--sweep-file", hc,
               "--model", model, "--out", lw, "--options",
               json.dumps(opts.get("lipwidth", {}))])
    else:
        write_rejected(lw, "lipwidth", "no video in this check", name=sid, status="missing")
    _main(["segment", "--session", session, "--sweep", sid, "--sweep-file", hc, "--ingested",
           ing, "--out", d / "segments" / f"{sid}.h5", "--options", seg_opts])
    _main(["parameters", "--session", session, "--sweep", sid, "--sweep-file", hc, "--lipwidth",
           lw, "--out", d / "parameters" / f"{sid}.h5"])
    _main(["targets", "--parameters", d / "parameters" / f"{sid}.h5", "--segments",
           d / "segments" / f"{sid}.h5", "--out", d / "targets" / f"{sid}.h5", "--options",
           tgt_opts])


def _truth_lipwidth(truth_path, sid, out):
    """A lip-width stage output made of the simulator's true per-frame widths (a perfect
    tracker): checks LipW resampling, extremes and normalisation apart from the tracker."""
    import h5py

    from pipeline.sweep import write_rejected, write_stage_h5

    with h5py.File(truth_path, "r") as f:
        g = f["sweeps"][sid] if sid in f["sweeps"] else None
        if g is None or "lipw_px" not in g:
            write_rejected(out, "lipwidth", "no true widths", name=sid, status="missing")
            return
        ft, w = g["frame_t_s"][()], g["lipw_px"][()]
    rest = (ft <= ft[0] + 0.3) | (ft >= ft[-1] - 0.3)
    write_stage_h5(out, "lipwidth", {"frame_t_s": ft, "width_px": w,
                                     "valid": np.ones(len(w), np.uint8)},
                   attrs={"method": "truth", "neutral_width_px": float(np.median(w[rest]))},
                   name=sid)


def run_demo(workdir, patterns=None, labels=True, video=False, threads=1, seed=20031,
             demo_overrides=None, after_simulate=None, lipw_truth=False) -> dict:
    """Simulate and process a demo corpus in ``workdir``; returns paths and the truth.

    after_simulate: called with the raw folder before processing (to plant faults)."""
    import yaml

    from pipeline.session import load_session, sweep_sheet
    from pipeline.demo.simulate import simulate_speaker

    work = Path(workdir)
    raw = work / "raw" / "demo"
    d = work / "derived" / "demo"
    cfg = {"enabled": True, "folder": str(work / "raw"), "speaker": "demo", "speakers": 1,
           "seed": seed, "noise_mm": 0.08, "quantisation_mm": 0.25, "head_motion": True,
           "dropouts": True, "video": bool(video), "faults": False,
           "patterns": list(patterns or [])}
    cfg.update(demo_overrides or {})
    t0 = time.perf_counter()
    if lipw_truth:
        cfg["video"] = True
    simulate_speaker(raw, "demo", cfg, threads=threads)
    session = raw / "session.yaml"
    if after_simulate is not None:
        after_simulate(raw)
    if not labels:
        doc = yaml.safe_load(session.read_text())
        for e in doc["sweeps"]:
            e.pop("labels", None)
        session = raw / "session_nolabels.yaml"
        session.write_text(yaml.safe_dump(doc, sort_keys=False))
    sess = load_session(session)
    rows = sweep_sheet(sess)
    for r in rows:
        _main(["ingest", "--session", session, "--sweep", r["sweep"], "--out",
               d / "ingest" / f"{r['sweep']}.h5"])
    rest = [d / "ingest" / f"{r['sweep']}.h5" for r in rows if r["kind"] in ("rest", "bite_plate")]
    _main(["reference-frame", "--inputs", *rest, "--out", d / "reference.json",
           "--options", "{}"])
    opts = {}
    if lipw_truth:
        opts["lipw_truth"] = str(raw / "ground_truth.h5")
    elif video:
        model = ROOT / "resources" / "face_landmark.tflite"
        if not model.is_file():
            model = d / "face_landmark.tflite"
            _main(["fetch-model", "--out", model])
        opts["model"] = model
    jobs = [(session, r["sweep"], d, video, opts) for r in rows]
    if threads > 1:
        import concurrent.futures as cf
        import multiprocessing as mp

        with cf.ProcessPoolExecutor(threads, mp_context=mp.get_context("fork")) as ex:
            list(ex.map(_one_sweep, jobs))
    else:
        for j in jobs:
            _one_sweep(j)
    params = [d / "parameters" / f"{r['sweep']}.h5" for r in rows]
    targets = [d / "targets" / f"{r['sweep']}.h5" for r in rows]
    _main(["normalise", "--parameters", *params, "--targets", *targets, "--out",
           d / "normalisation.json"])
    _main(["pattern-db", "--speaker", "demo", "--targets", *targets, "--normalisation",
           d / "normalisation.json", "--out", d / "pattern_db.h5", "--csv", d / "pattern_db.csv"])
    return {"raw": raw, "derived": d, "rows": rows, "truth": raw / "ground_truth.h5",
            "seconds": time.perf_counter() - t0}


def evaluate(res: dict, renormalise_truth: bool = False) -> dict:
    """RMSE per parameter of the database against the truth; LLipR > 0 visemes; auto hits.

    renormalise_truth: for a subset of the corpus, map the true targets through the same
    anchoring scheme over the recorded patterns (neutral 0), as the pipeline does with its raw
    values; the truth file's targets span the ranges over all 135 patterns."""
    from pipeline.inventory import CONSONANT_IDS, VOWEL_IDS
    from pipeline.normalise import anchors, normalise
    from pipeline.patterndb import load_pattern_db
    from pipeline.demo.simulate import load_ground_truth
    from pipeline.sweep import read_stage_h5

    db = load_pattern_db(res["derived"] / "pattern_db.h5")
    gt = load_ground_truth(res["truth"])
    out = {"present": int(db.present.sum()), "holes": db.holes, "rmse": {}, "max_abs": {}}
    for p in db.parameters:
        err = []
        m = None
        if renormalise_truth:
            tv = np.concatenate([np.asarray(gt["targets"][p][k], float)[db.present]
                                 for k in ("P_CV", "P_VC")])
            # the truth grows with opening (LJawH) and narrowing (LipW): the raw-unit
            # schemes of those two run the other way, so anchor the truth like its twin
            twin = {"LJawH": "TongueTipH", "LipW": "LipH"}.get(p, p)
            m = anchors(twin, tv, [""] * len(tv), neutral=0.0)
        for tab, key in ((db.P_CV, "P_CV"), (db.P_VC, "P_VC")):
            truth = np.asarray(gt["targets"][p][key], float)
            if m is not None:
                truth = normalise(twin, truth, m)
            e = (tab[p] - truth)[db.present]
            err.append(e)
        e = np.concatenate(err)
        e = e[np.isfinite(e)]
        out["rmse"][p] = float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")
        out["max_abs"][p] = float(np.max(np.abs(e))) if e.size else float("nan")
    pos = set()
    for ci, c in enumerate(CONSONANT_IDS):
        for vi, v in enumerate(VOWEL_IDS):
            if db.present[ci, vi]:
                if db.P_CV["LLipR"][ci, vi] > 0:
                    pos.add(c)
                if db.P_VC["LLipR"][ci, vi] > 0:
                    pos.add(v)
    out["llipr_positive_visemes"] = sorted(pos)
    # automatic segmentation: does the found C3 / V3 contain the true C3 / V3 centre?
    hits, n = 0, 0
    for r in res["rows"]:
        if r["kind"] != "pattern":
            continue
        seg, st = read_stage_h5(res["derived"] / "segments" / f"{r['sweep']}.h5")
        if seg is None or seg["attrs"].get("source") != "auto":
            continue
        n += 1
        ph = gt["sweeps"][r["raw_id"]]["phones"]
        lab = [x for x in ph["label"]]
        speech = [i for i, x in enumerate(lab) if x not in ("", "_", "sil", "<p:>")]
        ci, vi = speech[4], speech[5]  # third syllable: C3 V3
        ok = True
        for k, ti in (("C", ci), ("V", vi)):
            centre = 0.5 * (ph["start_s"][ti] + ph["end_s"][ti])
            j = [i for i in range(len(seg["kind"])) if seg["kind"][i] == k
                 and seg["syllable"][i] == 3]
            if not j or not (seg["start_s"][j[0]] <= centre <= seg["end_s"][j[0]]):
                ok = False
        hits += ok
    if n:
        out["auto_hit_rate"] = hits / n
        out["auto_sweeps"] = n
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--patterns", default="", help="comma-separated pattern ids (default all)")
    ap.add_argument("--no-labels", action="store_true", help="automatic segmentation")
    ap.add_argument("--video", action="store_true", help="simulate video and measure LipW")
    ap.add_argument("--lipw-truth", action="store_true",
                    help="video simulated, LipW from the true widths (no tracker)")
    ap.add_argument("--workdir", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args(argv)
    pats = [p for p in a.patterns.split(",") if p]
    with tempfile.TemporaryDirectory() as tmp:
        work = a.workdir or Path(tmp)
        res = run_demo(work, pats, labels=not a.no_labels, video=a.video, threads=a.threads,
                       lipw_truth=a.lipw_truth)
        ev = evaluate(res, renormalise_truth=bool(pats))
    print(f"patterns present: {ev['present']}, holes: {len(ev['holes'])}, "
          f"time {res['seconds']:.1f} s")
    for p, v in ev["rmse"].items():
        print(f"  {p:12s} RMSE {v:.4f}  max |err| {ev['max_abs'][p]:.4f}")
    print(f"  visemes with LLipR > 0: {ev['llipr_positive_visemes']}")
    if "auto_hit_rate" in ev:
        print(f"  automatic segmentation: third syllable found in {100 * ev['auto_hit_rate']:.1f} %"
              f" of {ev['auto_sweeps']} sweeps")
    if ev["holes"]:
        print("  holes:", json.dumps(ev["holes"], indent=1)[:2000])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
