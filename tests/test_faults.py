"""The fault corpus: the plan, the injected faults, and their detection per stage."""

import json

import numpy as np
import pytest

from pipeline.demo import faults as F
from pipeline import headmotion as H
from pipeline.errors import DataError, InputError
from pipeline.demo.simulate import demo_sessions
from pipeline.sweep import Sweep

PATTERNS = ["p-a", "p-ih", "t-e", "t-oh", "k-i", "k-uh", "f-o", "f-oeh", "s-u", "s-yh", "sh-eh",
            "sh-schwa", "ch-oe", "ch-er", "x-y", "l-a", "l-ih"]
#: with these too, there is a pattern sweep for every fault when the corpus has video
MORE_PATTERNS = ["p-e", "t-a", "k-o"]
CFG = {"enabled": True, "speaker": "demo", "seed": 20031, "noise_mm": 0.08,
       "quantisation_mm": 0.25, "head_motion": True, "dropouts": True, "video": False,
       "patterns": PATTERNS}


def _clean_doc(**kw):
    return demo_sessions({**CFG, **kw, "faults": False})["demo"][1]


def test_plan_is_deterministic_and_one_fault_per_pattern_sweep():
    doc = _clean_doc()
    plan = F.plan_faults(doc, 20031)
    assert plan == F.plan_faults(doc, 20031)
    assert plan != F.plan_faults(doc, 1)
    names = [f["fault"] for f in plan]
    assert names == [f[0] for f in F.FAULTS if not f[1]]  # no video: no video faults
    assert len({f["sweep"] for f in plan}) == len(plan)
    kinds = {s["id"]: s["kind"] for s in doc["sweeps"]}
    assert all(kinds[f["sweep"]] == "pattern" for f in plan)
    with_video = F.plan_faults(_clean_doc(video=True, patterns=PATTERNS + MORE_PATTERNS), 20031)
    assert [f["fault"] for f in with_video] == [f[0] for f in F.FAULTS]  # every fault once


def test_fewer_sweeps_than_faults_take_the_first_faults():
    plan = F.plan_faults(_clean_doc(patterns=["p-a", "t-i"]), 3)
    assert [f["fault"] for f in plan] == [F.FAULTS[0][0], F.FAULTS[1][0]]


def test_session_faults_reach_the_parse_time_documents():
    clean = _clean_doc()
    faulted = demo_sessions({**CFG, "faults": True})["demo"][1]
    plan = F.plan_faults(clean, 20031)
    by = {f["fault"]: f["sweep"] for f in plan}
    ids = [s["id"] for s in faulted["sweeps"]]
    assert by["duplicated_sweep"] + "_dup" in ids
    assert by["unsafe_name"] + F.UNSAFE_ID_SUFFIX in ids and by["unsafe_name"] not in ids
    assert len(ids) == len(clean["sweeps"]) + 1
    dup = next(s for s in faulted["sweeps"] if s["id"] == by["duplicated_sweep"] + "_dup")
    orig = next(s for s in faulted["sweeps"] if s["id"] == by["duplicated_sweep"])
    assert (dup["study"], dup["number"]) == (orig["study"], orig["number"])


def test_duplicate_of_finds_the_earlier_entry_only(tmp_path):
    from pipeline.session import Session, duplicate_of

    doc = demo_sessions({**CFG, "faults": True})["demo"][1]
    s = Session(tmp_path / "session.yaml", doc)
    dups = {e["id"]: duplicate_of(s, e) for e in doc["sweeps"]}
    found = {k: v for k, v in dups.items() if v}
    assert len(found) == 1
    (k, v), = found.items()
    assert k == v + "_dup"


# ---------------------------------------------------------------------------------------------
# detection in head correction


def _moving_sweep(n=600, fs=200.0, seed=0):
    """A sweep with noise and quantisation like the virtual speaker's."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    pos = np.zeros((n, 5, 2))
    pos[:, 0] = [-4.0, 46.0]
    pos[:, 1] = [0.0, 0.0]
    pos[:, 2, 0] = 10 + 3 * np.sin(2 * np.pi * 2 * t)
    pos[:, 2, 1] = -5 + 2 * np.cos(2 * np.pi * 1.5 * t)
    pos[:, 3, 0] = -40 + 4 * np.sin(2 * np.pi * 3 * t)
    pos[:, 3, 1] = -5 + 3 * np.sin(2 * np.pi * 2.5 * t)
    pos[:, 4] = [0.0, 0.0]  # an unused channel reading zeros
    pos += [60.0, -30.0]
    pos[:, 4] = 0.0
    pos[:, :4] += 0.08 * rng.standard_normal((n, 4, 2))
    pos = np.round(pos / 0.25) * 0.25
    return pos, ["nose", "upper_incisor", "upper_lip", "tongue_dorsum", "other"], fs


def _correct(pos, roles, fs, **opts):
    return H.correct_sweep(Sweep(pos, [str(i) for i in range(len(roles))], roles, fs,
                                 name="toy"), None, opts)


def test_clean_sweep_has_no_repairs():
    pos, roles, fs = _moving_sweep()
    out, qc = _correct(pos, roles, fs)
    assert qc["repairs"] == [] and qc["n_spikes"] == 0
    assert out.valid[:, :4].all()


def test_spikes_are_removed_and_filled():
    pos, roles, fs = _moving_sweep()
    clean, _ = _correct(pos, roles, fs)
    bad = pos.copy()
    for k in (150, 300, 451):
        bad[k, 3, 0] += 20.0
    out, qc = _correct(bad, roles, fs)
    spikes = [r for r in qc["repairs"] if r["kind"] == "spike"]
    assert [round(r["start_s"] * fs) for r in spikes] == [150, 300, 451]
    assert {r["role"] for r in spikes} == {"tongue_dorsum"}
    assert qc["gaps_filled"] == 3 and out.valid[:, 3].all()
    np.testing.assert_allclose(out.pos_mm[:, 3], clean.pos_mm[:, 3], atol=0.5)


@pytest.mark.parametrize("code", [0.0, 300.0])
def test_zero_and_constant_code_dropouts_become_gaps(code):
    pos, roles, fs = _moving_sweep()
    bad = pos.copy()
    bad[200:208, 2] = code  # 40 ms: filled
    bad[400:460, 3] = code  # 300 ms: left
    out, qc = _correct(bad, roles, fs)
    kinds = {(r["role"], r["kind"], round(r["start_s"] * fs), round(r["end_s"] * fs))
             for r in qc["repairs"]}
    kind = "zeros" if code == 0 else "constant"
    assert kinds == {("upper_lip", kind, 200, 208), ("tongue_dorsum", kind, 400, 460)}
    assert out.valid[200:208, 2].all()
    assert not out.valid[400:460, 3].any()
    assert qc["gaps_left_list"] == [{"coil": 3, "role": "tongue_dorsum", "start_s": 2.0,
                                     "end_s": 2.3}]
    assert out.valid[:, 4].all()  # the unused zero channel is left alone


def test_reference_slip_rejects_the_sweep_with_its_time():
    pos, roles, fs = _moving_sweep()
    bad = pos.copy()
    v = bad[300, 0] - bad[300, 1]
    bad[300:, 0] += 3.0 * v / np.linalg.norm(v)
    with pytest.raises(DataError, match=r"slipped at 1\.(49|50)\d s.*\+3\.\d\d mm"):
        _correct(bad, roles, fs)
    # a short loose stretch is the rigidity check's (masked), not a slip
    short = pos.copy()
    short[300:320, 0, 1] += 2.0
    out, qc = _correct(short, roles, fs)
    assert qc["n_masked_rigidity"] == 20


# ---------------------------------------------------------------------------------------------
# the written corpus


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    from pipeline.demo.simulate import simulate_speaker

    folder = tmp_path_factory.mktemp("faults") / "demo"
    simulate_speaker(folder, "demo", {**CFG, "faults": True})
    return folder


def test_corpus_documents_every_fault(corpus):
    faults = json.loads((corpus / "faults.json").read_text())
    md = (corpus / "FAULTS.md").read_text()
    assert len(faults) == len([f for f in F.FAULTS if not f[1]])
    for f in faults:
        assert set(f) == {"sweep", "fault", "where", "expected"}
        assert f"| {f['sweep']} | {f['fault']} |" in md


def test_file_faults_give_input_errors_naming_the_file(corpus):
    from pipeline.io import read_session_sweep
    from pipeline.session import Session

    import yaml

    doc = yaml.safe_load((corpus / "session.yaml").read_text())
    s = Session(corpus / "session.yaml", doc)
    plan = {f["fault"]: f["sweep"] for f in json.loads((corpus / "faults.json").read_text())}
    entry = {e["id"]: e for e in doc["sweeps"]}
    expect = {"truncated_coordinates": r"\.0\d\d: file size",
              "wrong_channel_count": r"(\.0\d\d: file size|\.PRT: sweep \d\d sample count)",
              "pattern_not_recorded": r"\.0\d\d"}
    for fault, pattern in expect.items():
        with pytest.raises(InputError, match=pattern):
            read_session_sweep(s, entry[plan[fault]])
    sw = read_session_sweep(s, entry[plan["missing_tilt"]])  # tilt is optional
    assert "tilt" not in sw.extra


def test_textgrid_faults_are_caught_by_the_label_checks(corpus):
    from pipeline.segments import check_segments, read_textgrid

    plan = {f["fault"]: f["sweep"] for f in json.loads((corpus / "faults.json").read_text())}
    with pytest.raises(InputError, match="overlap"):  # praatio's own check, as InputError
        segs = read_textgrid(corpus / "labels" / f"{plan['textgrid_overlap']}.TextGrid")
        check_segments(segs, "x", 0.0, 10.0)
    segs = read_textgrid(corpus / "labels" / f"{plan['textgrid_missing_segment']}.TextGrid")
    labels = [lab for _, _, lab in segs if lab not in ("", "_")]
    assert len(labels) == 7


def test_signal_faults_are_found_in_the_written_sweeps(corpus):
    """The corpus's signal faults, read back and head-corrected, give the planned outcome."""
    import yaml

    from pipeline.io import read_session_sweep
    from pipeline.session import Session

    doc = yaml.safe_load((corpus / "session.yaml").read_text())
    s = Session(corpus / "session.yaml", doc)
    plan = {f["fault"]: f["sweep"] for f in json.loads((corpus / "faults.json").read_text())}
    entry = {e["id"]: e for e in doc["sweeps"]}

    def qc(fault):
        return H.correct_sweep(read_session_sweep(s, entry[plan[fault]]), None)[1]

    with pytest.raises(DataError, match="slipped"):
        qc("reference_slip")
    spikes = [r for r in qc("spikes")["repairs"] if r["kind"] == "spike"]
    assert len(spikes) == 3 and {r["role"] for r in spikes} == {"tongue_dorsum"}
    z = qc("dropout_zeros")
    assert [(r["role"], r["kind"]) for r in z["repairs"]] == [("jaw", "zeros")]
    c = qc("dropout_constant")
    assert [(r["role"], r["kind"]) for r in c["repairs"]] == [("tongue_tip", "constant")]
    assert any(g["role"] == "tongue_tip" for g in c["gaps_left_list"])
    n = qc("dropout_nan")
    assert n["gaps_filled"] >= 1 and n["repairs"] == []


# ---------------------------------------------------------------------------------------------
# the whole workflow on the fault corpus


def _h5_datasets(path):
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                v = obj[()]
                out[name] = repr(v.tolist()) if getattr(v, "dtype", None) is not None and \
                    v.dtype.kind == "O" else np.asarray(v).tobytes()
        f.visititems(visit)
        out["@status"] = f.attrs.get("status")
    return out


@pytest.mark.slow
def test_fault_corpus_builds_and_every_fault_gets_its_answer(tmp_path):
    """``snakemake all`` on the fault corpus (no video: the video faults are checked in the
    full run of docs/HARDENING.md); every fault once in the report with the right reason;
    the targets of every unaffected sweep equal those of a clean run."""
    import html
    import re

    import yaml

    from test_hardening import copy_project, snakemake

    from pipeline.reporting.report import coverage, sweep_flags, sweep_patterns, sweep_statuses
    from pipeline.session import safe_sweep_id

    def project(name, faults):
        proj = copy_project(tmp_path / name)
        cfg = proj / "faults.yaml"
        cfg.write_text(yaml.safe_dump({
            "demo": {**{k: v for k, v in CFG.items() if k != "enabled"}, "enabled": True,
                     "folder": "raw/demo", "faults": faults},
            "fit": {"random_search_seconds": 1, "starts": 2}}))
        return proj, cfg

    proj, cfg = project("faulty", True)
    snakemake(proj, f"--configfile={cfg}", "all", timeout=900)
    folder = proj / "raw" / "demo" / "demo"
    plan = json.loads((folder / "faults.json").read_text())
    assert (folder / "FAULTS.md").is_file()
    d = proj / "derived"
    statuses = sweep_statuses(d, "demo")
    cov = coverage(statuses, sweep_patterns(d, "demo", statuses))
    rejected = {r["sweep"]: r for r in cov["rejections"]}
    flags = sweep_flags(d, "demo")
    page = html.unescape((proj / "reports" / "index.html").read_text())

    expect_rejected = {  # fault -> (stage, words of the reason)
        "reference_slip": ("headcorrect", "reference coil slipped"),
        "truncated_coordinates": ("ingest", "file size"),
        "wrong_channel_count": ("ingest", r"(file size|sample count)"),
        "textgrid_overlap": ("segments", "overlap"),
        "textgrid_missing_segment": ("segments", "CVCVCVCV"),
        "pattern_not_recorded": ("ingest", "no such file"),
        "duplicated_sweep": ("ingest", "duplicated entry"),
        "unit_0p1mm": ("ingest", r"cross-sweep consistency: .*distances 0\.10 x the session's"),
        "swapped_reference": ("ingest", "cross-sweep consistency: reference distance "
                                        "nose-upper_incisor"),
    }
    expect_flag = {"dropout_nan": "gap(s) filled", "dropout_zeros": "read (0, 0)",
                   "dropout_constant": "constant code", "spikes": "3 spike(s) on tongue_dorsum",
                   "missing_tilt": "tilt file"}
    faulted = set()
    for f in plan:
        sweep = f["sweep"]
        ids = [safe_sweep_id(i) for i in F.faulted_id(plan, sweep)]
        faulted.update(ids)
        if f["fault"] in expect_rejected:
            stage, words = expect_rejected[f["fault"]]
            sid = ids[-1]  # the duplicate, not the original, is rejected
            assert sid in rejected, (f, sorted(rejected))
            assert rejected[sid]["stage"] == stage and re.search(words, rejected[sid]["reason"])
            table = page[page.index("<h4>Rejected sweeps"):]
            table = table[:table.index("</table>")]
            assert table.count(f"<tr><td>{sid}</td>") == 1
            assert table.count(rejected[sid]["reason"][:60]) == 1
            if f["fault"] == "duplicated_sweep":
                assert ids[0] not in rejected
        elif f["fault"] in expect_flag:
            rows = [r for r in flags if r["sweep"] == ids[0] and expect_flag[f["fault"]] in r["what"]]
            assert len(rows) == 1, (f, [r for r in flags if r["sweep"] == ids[0]])
            assert ids[0] not in rejected
        else:  # unsafe name: built like any other sweep
            assert f["fault"] == "unsafe_name"
            assert ids[0] not in rejected and statuses[ids[0]]["targets"]["status"] == "ok"
    # nothing else rejected
    assert set(rejected) <= faulted
    assert (d / "demo" / "pattern_db.h5").is_file() and (d / "demo" / "models" /
                                                        "dominance.h5").is_file()

    # unaffected targets: equal to a clean corpus's, byte for byte
    unaffected = {f["sweep"]: safe_sweep_id(F.faulted_id(plan, f["sweep"])[0]) for f in plan
                  if f["fault"] in ("unsafe_name", "missing_tilt")}
    touched = {f["sweep"] for f in plan}
    clean_doc = _clean_doc()
    for e in clean_doc["sweeps"]:
        if e["id"] not in touched and e["kind"] == "pattern":
            unaffected[e["id"]] = e["id"]
    assert len(unaffected) >= 3
    clean, ccfg = project("clean", False)
    snakemake(clean, f"--configfile={ccfg}",
              *[f"derived/demo/targets/{s}.h5" for s in unaffected], timeout=900)
    for clean_id, faulty_id in unaffected.items():
        want = _h5_datasets(clean / "derived" / "demo" / "targets" / f"{clean_id}.h5")
        got = _h5_datasets(d / "demo" / "targets" / f"{faulty_id}.h5")
        assert want["@status"] == "ok" and got == want, clean_id
