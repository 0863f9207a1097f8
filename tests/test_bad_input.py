"""Bad input, second round: each case ends in a clear error or rejection naming the file and
the field or sample (docs/HARDENING.md, "Bad input: the second round"). The workflow cases
(every sweep rejected; the fault corpus) are at the end and in tests/test_faults.py."""

import json
import os
import stat
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from pipeline.errors import ConfigError, DataError, InputError, not_a_file
from pipeline.session import load_session

from test_hardening import make_raw


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """A lab-style raw folder (AG100 + TextGrids, two patterns, two rest trials)."""
    return make_raw(tmp_path_factory.mktemp("lab") / "lab")


def _session_copy(lab, tmp_path, edit=None, text=None):
    """``lab``'s session.yaml beside copies of its files, edited as a document or a text."""
    import shutil

    folder = tmp_path / "lab"
    shutil.copytree(lab, folder, ignore=shutil.ignore_patterns("session.yaml"))
    doc = yaml.safe_load((lab / "session.yaml").read_text())
    if edit is not None:
        edit(doc)
    out = text(yaml.safe_dump(doc, sort_keys=False)) if text else yaml.safe_dump(doc,
                                                                               sort_keys=False)
    (folder / "session.yaml").write_text(out)
    return folder / "session.yaml"


def _entry(session, sweep):
    return next(e for e in session.doc["sweeps"] if e["id"] == sweep)


# ---------------------------------------------------------------------------------------------
# 1 a YAML alias bomb; 7 duplicate keys


def test_alias_bomb_is_refused_in_under_a_second(lab, tmp_path):
    bomb = 'lol: &a0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n' + "".join(
        f"l{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]\n" for i in range(1, 10))
    # under a key of any name: the loader refuses it before the schema sees the document
    path = _session_copy(lab, tmp_path, text=lambda t: t + "comment_block:\n  "
                         + bomb.replace("\n", "\n  ").rstrip() + "\n")
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=r"session\.yaml: not valid YAML: an alias \(\*name\) "
                                          r"of the sequence anchored at line \d+"):
        load_session(path)
    assert time.perf_counter() - t0 < 1.0


def test_duplicate_keys_are_an_error_naming_both_lines(lab, tmp_path):
    def text(t):
        # a second sweeps: key with only the rest trials (the first one's patterns would vanish)
        doc = yaml.safe_load(t)
        rest = [e for e in doc["sweeps"] if e["kind"] == "rest"]
        return t + yaml.safe_dump({"sweeps": rest}, sort_keys=False)
    path = _session_copy(lab, tmp_path, text=text)
    lines = path.read_text().splitlines()
    first = lines.index("sweeps:") + 1
    second = len(lines) - lines[::-1].index("sweeps:")
    with pytest.raises(ConfigError, match=rf"key 'sweeps' on line {second} repeats the key of "
                                          rf"line {first}"):
        load_session(path)


def test_scalar_aliases_stay_allowed_merge_keys_do_not():
    from pipeline.config import _safe_load

    assert _safe_load("a: &v 3\nb: *v\n") == {"a": 3, "b": 3}
    with pytest.raises(Exception, match="merge key"):
        _safe_load("base: &b {p: 1}\nq:\n  <<: *b\n")


# ---------------------------------------------------------------------------------------------
# 3 a pattern id not in the inventory; 8 two channels with the same role


def test_unknown_pattern_id_is_refused_naming_the_sweep(lab, tmp_path):
    def edit(doc):
        next(e for e in doc["sweeps"] if e["kind"] == "pattern")["pattern"] = "k-q"
    with pytest.raises(ConfigError, match=r"sweeps\[\d+\] \('p-a'\) pattern 'k-q': expected a "
                                          r"pattern id .*consonants p, t, k.*vowels a, e"):
        load_session(_session_copy(lab, tmp_path, edit))


def test_two_channels_with_one_role_are_refused(lab, tmp_path):
    def edit(doc):
        doc["channels"]["4"] = "jaw"  # the lower-lip channel, beside channel 5 (jaw)
    with pytest.raises(ConfigError, match=r"channels: role 'jaw' given to channel '4' and to "
                                          r"channel '5'"):
        load_session(_session_copy(lab, tmp_path, edit))


def test_reader_refuses_two_coils_read_as_one_role():
    from pipeline.io._common import roles_for

    with pytest.raises(InputError, match=r"channels 'jaw' and 'li'.*both read as 'jaw'"):
        roles_for(["jaw", "li", "tt"], [1, 2, 3], {}, "x.pos")
    assert roles_for(["a", "b"], [1, 2], {}, "x.pos") == ["other", "other"]


# ---------------------------------------------------------------------------------------------
# 4 a 1 MHz sample rate; 11 the session's rate against the file's


def test_absurd_sample_rate_rejects_at_ingest_naming_the_field(lab, tmp_path):
    from pipeline.io import read_session_sweep
    from pipeline.io.ag100 import read_ag100_protocol

    prt = next(lab.glob("*.PRT"))

    def edit(doc):
        doc["sample_rate_hz"] = 1e6
    s = load_session(_session_copy(lab, tmp_path, edit))
    (s.folder / prt.name).unlink()  # without the protocol the session's rate is the only one
    assert "sample_rate_hz" in read_ag100_protocol(prt)["system"]
    with pytest.raises(InputError, match=r"session\.yaml: sample_rate_hz: expected an "
                                         r"articulograph's rate between 10 and 10000 Hz, "
                                         r"found 1e\+06 Hz"):
        read_session_sweep(s, _entry(s, "rest1"))


def test_target_smoothing_window_longer_than_the_track():
    from pipeline.targets import min_motion_target, smoothed_speed

    t = np.arange(50) / 1e6
    x = np.sin(np.arange(50) / 5.0)
    sp = smoothed_speed(t, x, 0.02)  # a 20000-sample window over 50 samples
    assert sp.shape == x.shape and np.isfinite(sp).all()
    tt, v = min_motion_target(t, x, t[0], t[-1], 0.02)
    assert np.isfinite(tt) and np.isfinite(v)


def test_session_rate_disagreeing_with_the_protocol_names_both(lab, tmp_path):
    from pipeline.io import read_session_sweep

    def edit(doc):
        doc["sample_rate_hz"] = 1
    s = load_session(_session_copy(lab, tmp_path, edit))
    with pytest.raises(InputError, match=r"\.PRT: system parameter sample_rate_hz: expected the "
                                         r"session's sample_rate_hz 1 Hz.*found 200 Hz"):
        read_session_sweep(s, _entry(s, "rest1"))


def test_pos_header_rate_disagreeing_with_the_option(tmp_path):
    from pipeline.io.pos import read_pos_sweep, write_pos

    write_pos(tmp_path / "a.pos", np.zeros((20, 12, 7), np.float32), fs_hz=250.0)
    with pytest.raises(InputError, match=r"a\.pos: header SamplingFrequencyHz: expected the "
                                         r"session's sample_rate_hz 200 Hz.*250 Hz"):
        read_pos_sweep(tmp_path / "a.pos", {}, {"sample_rate_hz": 200})
    assert read_pos_sweep(tmp_path / "a.pos", {}, {"sample_rate_hz": 250}).fs_hz == 250


# ---------------------------------------------------------------------------------------------
# 5 a speaker folder whose name is not UTF-8


def test_speaker_folder_not_utf8_is_refused_at_parse_time(lab, tmp_path):
    import shutil

    from pipeline.session import find_sessions

    raw = tmp_path / "raw"
    raw.mkdir()
    bad = os.fsdecode(bytes(raw) + b"/sprecher_\xfc")  # Latin-1 u-umlaut
    try:
        os.mkdir(bad)
    except (OSError, UnicodeEncodeError):
        pytest.skip("this file system refuses names that are not UTF-8")
    shutil.copy(lab / "session.yaml", os.path.join(bad, "session.yaml"))
    with pytest.raises(ConfigError, match=r"sprecher_\\xfc.*speaker folder: expected a UTF-8 "
                                          r"name"):
        find_sessions(raw)


# ---------------------------------------------------------------------------------------------
# 6 a phone of 1e9 ms; 20 real MBROLA notations


def test_absurd_phone_duration_is_an_error_naming_the_line():
    from pipeline.phonechain import parse_phone_text, viseme_chain

    phones, lines = parse_phone_text("_ 50\na 1e9\n_ 50\n", "long.pho")
    with pytest.raises(InputError, match=r"long\.pho: line 2: expected a positive duration of "
                                         r"at most 600 s for phone 'a', found 1e\+06 s"):
        viseme_chain(phones, "long.pho", lines)


def test_frame_count_is_bounded(tmp_path):
    from pipeline.synthesize import MAX_FRAMES, check_frames

    assert check_frames(10.0, 100.0) == 1000
    with pytest.raises(InputError, match=r"x\.pho: duration: expected at most 10,000,000 frames"):
        check_frames(MAX_FRAMES / 100.0 + 1, 100.0, "x.pho")


MBROLA_CASES = {
    # pitch as (position,Hz) pairs, as several voices' own test files write it
    "paren_pitch.pho": b"; parenthesised pitch points\n_ 100\nm 80 (0,110) (50,115)\n"
                       b"a 160 (20,120) (80,105)\n_ 100\n",
    "cr_only.pho": b"_ 100\rm 80 0 110\ra 160 50 120\r_ 100\r",
    "crlf.pho": b"_ 100\r\nm 80 0 110 100 112\r\na 160\r\n_ 100\r\n",
    "nul_bytes.pho": b"_ 100\nm\x00 80 0 110\na 160\x00\n_ 100\n\x00",
    "flush_and_breath.pho": b"_ 100\nm 80\na 160\n#\nbr 200\na 120\n_ 100\n",
    "style_suffix.pho": b"_ 100\nm_loud 80 50 130\na_soft 160\n_ 100\n",
    "latin1_comment.pho": b"; Gr\xfc\xdfe aus M\xfcnchen\n_ 100\nm 80\na 160\n_ 100\n",
}


@pytest.mark.parametrize("name", sorted(MBROLA_CASES))
def test_mbrola_notations_are_read_as_mbrola_reads_them(tmp_path, name):
    from pipeline.phonechain import read_phone_file

    p = tmp_path / name
    p.write_bytes(MBROLA_CASES[name])
    chain = read_phone_file(p)
    speech = [v for v in chain.visemes if v != "pause"]
    assert speech[:2] == ["p", "a"], chain.visemes  # /m/ is in the bilabial viseme p
    assert chain.visemes[0] == "pause" and chain.visemes[-1] == "pause"


def test_voice_specific_pause_symbol_and_unknown_phones(tmp_path):
    from pipeline.phonechain import read_phone_file

    p = tmp_path / "voice.pho"
    p.write_text("_ 100\nm 80\nVOX_BREATH 150\na 160\n_ 100\n")
    with pytest.raises(InputError, match=r"voice\.pho: line 3: phone 'VOX_BREATH'"):
        read_phone_file(p)
    chain = read_phone_file(p, pauses=["VOX_BREATH"])
    assert chain.visemes == ["pause", "p", "pause", "a", "pause"]
    p.write_text("_ 100\nm 80 (0,110) (50)\n")
    with pytest.raises(InputError, match=r"line 2: expected pitch as \(position %, Hz\) points, "
                                         r"found 3 numbers"):
        read_phone_file(p)


# ---------------------------------------------------------------------------------------------
# 13 a link out of the raw folder; 14 the same recording twice


def test_coordinate_file_linked_out_of_the_raw_folder_rejects_the_sweep(lab, tmp_path):
    from pipeline.io import read_session_sweep
    from pipeline.session import sweep_inputs

    path = _session_copy(lab, tmp_path)
    s = load_session(path)
    e = _entry(s, "p-a")
    coords = s.folder / f"{e['study']}.0{e['number']:02d}"
    outside = tmp_path / "elsewhere.001"
    coords.rename(outside)
    coords.symlink_to(outside)
    with pytest.raises(InputError, match=r"\.0\d\d: coords_1_5: expected a file inside .*, "
                                         r"found a symbolic link to "):
        read_session_sweep(s, e)
    # the workflow does not track the file outside (the sweep's other files it does)
    assert coords not in sweep_inputs(s, e) and len(sweep_inputs(s, e)) >= 2


def test_same_recording_twice_is_one_recording(lab, tmp_path):
    from pipeline.session import duplicate_of

    def edit(doc):
        e = next(e for e in doc["sweeps"] if e["kind"] == "pattern")
        doc["sweeps"].append({**e, "id": e["id"] + "_again", "study": "./" + e["study"]})
    s = load_session(_session_copy(lab, tmp_path, edit))
    again = s.doc["sweeps"][-1]
    assert duplicate_of(s, again) == "p-a"
    assert duplicate_of(s, _entry(s, "p-a")) is None


# ---------------------------------------------------------------------------------------------
# 15 slip message; 16 TextGrid tiers; 17 a PNG renamed .avi; 18 what is found instead of a file


def test_slip_message_says_what_was_measured_against_what():
    from test_faults import _correct, _moving_sweep

    pos, roles, fs = _moving_sweep()
    bad = pos.copy()
    v = bad[300, 0] - bad[300, 1]
    bad[300:, 0] += 1.8 * v / np.linalg.norm(v)
    with pytest.raises(DataError, match=r"the nose-incisor distance \(its 0\.25 s running "
                                        r"median\) spans \d\.\d\d mm over the sweep, more than "
                                        r"slip_tolerance_mm 1\.5 mm; median \d+\.\d\d mm before "
                                        r"and \d+\.\d\d mm after, a step of \+1\.\d\d mm"):
        _correct(bad, roles, fs)


def test_textgrid_without_a_phones_tier_names_its_tiers(tmp_path):
    from praatio import textgrid
    from praatio.utilities.constants import Interval

    from pipeline.segments import read_textgrid

    tg = textgrid.Textgrid()
    tg.addTier(textgrid.IntervalTier("words", [Interval(0.0, 1.0, "titititi")], 0.0, 1.0))
    tg.save(str(tmp_path / "w.TextGrid"), format="long_textgrid", includeBlankSpaces=True)
    with pytest.raises(InputError, match=r"w\.TextGrid: tiers: expected an interval tier named "
                                         r"'phones'.*found tiers \['words'\] \(tier 'words' has "
                                         r"'titititi', not a phone\)"):
        read_textgrid(tmp_path / "w.TextGrid")
    tg.addTier(textgrid.IntervalTier("segs", [Interval(0.0, 0.5, "t"), Interval(0.5, 1.0, "i")],
                                     0.0, 1.0))
    tg.save(str(tmp_path / "w.TextGrid"), format="long_textgrid", includeBlankSpaces=True)
    assert [lab for _, _, lab in read_textgrid(tmp_path / "w.TextGrid")] == ["t", "i"]


def test_png_renamed_avi_is_not_a_decodable_video(tmp_path):
    import cv2

    from pipeline.steps.lipwidth import VideoMissing, read_video

    cv2.imwrite(str(tmp_path / "still.png"), np.full((288, 360, 3), 120, np.uint8))
    os.rename(tmp_path / "still.png", tmp_path / "s01.avi")
    with pytest.raises(VideoMissing, match=r"s01\.avi: not a decodable video: the file is a PNG "
                                           r"image"):
        read_video(tmp_path / "s01.avi", 25.0)
    (tmp_path / "junk.avi").write_bytes(b"not a video at all" * 50)
    with pytest.raises(VideoMissing, match=r"junk\.avi: not a decodable video"):
        read_video(tmp_path / "junk.avi", 25.0)


def test_what_is_found_where_a_file_was_expected(tmp_path):
    from pipeline.io._common import require_file

    os.mkfifo(tmp_path / "fifo.pos")
    (tmp_path / "dir.pos").mkdir()
    (tmp_path / "dangling.pos").symlink_to(tmp_path / "gone")
    expect = {"fifo.pos": "a FIFO (named pipe)", "dir.pos": "a directory",
              "dangling.pos": "a dangling symbolic link", "none.pos": "no such file"}
    for name, what in expect.items():
        with pytest.raises(InputError, match=rf"{name}: file: expected the .pos file, found "
                                             rf"{what.replace('(', '.').replace(')', '.')}"):
            require_file(tmp_path / name, ".pos")
    try:
        open(os.fsencode(tmp_path) + b"/m\xfcnchen.pos", "wb").close()
    except OSError:
        pytest.skip("this file system refuses names that are not UTF-8")
    assert "not UTF-8: 'm\\udcfcnchen.pos'" in not_a_file(tmp_path / "münchen.pos")


# ---------------------------------------------------------------------------------------------
# 9, 10, 12 cross-sweep consistency


def _features(n=8, seed=0):
    from pipeline.consistency import sweep_features

    from test_faults import _moving_sweep

    out = {}
    for k in range(n):
        pos, roles, fs = _moving_sweep(seed=seed + k)
        pos = pos[:, :4]
        out[f"s{k}"] = sweep_features(pos, roles[:4])
    return out, roles[:4]


def test_consistency_rejects_another_unit_and_a_swapped_reference_coil():
    from pipeline.consistency import check_session, sweep_features

    from test_faults import _moving_sweep

    feats, roles = _features()
    res = check_session(feats)
    assert all(v["status"] == "ok" for v in res["sweeps"].values()), res
    pos, _, _ = _moving_sweep(seed=99)
    pos = pos[:, :4]
    feats["tenth"] = sweep_features(pos * 0.1, roles)
    feats["swapped"] = sweep_features(pos[:, [2, 1, 0, 3]], roles)
    res = check_session(feats)["sweeps"]
    assert res["tenth"]["status"] == "rejected"
    assert any("distances 0.10 x the session's median" in r for r in res["tenth"]["reasons"])
    assert res["swapped"]["status"] == "rejected"
    assert "reference distance nose-upper_incisor" in res["swapped"]["reasons"][0]
    assert all(res[f"s{k}"]["status"] == "ok" for k in range(8))


def test_consistency_flags_a_video_of_another_frame_size():
    from pipeline.consistency import check_session

    feats, _ = _features(5)
    for k, f in enumerate(feats.values()):
        f["frame_px"] = [360, 288] if k else [180, 144]
    res = check_session(feats)["sweeps"]
    assert res["s0"]["video"].startswith("video frame 180x144 px, the session's videos are "
                                         "360x288 px (4 of 5)")
    assert all(res[f"s{k}"]["video"] is None for k in range(1, 5))


def test_consistency_needs_enough_sweeps():
    from pipeline.consistency import check_session

    feats, _ = _features(2)
    feats["s1"]["distance_mm"] = {k: v * 0.1 for k, v in feats["s1"]["distance_mm"].items()}
    assert all(v["status"] == "ok" for v in check_session(feats)["sweeps"].values())


# ---------------------------------------------------------------------------------------------
# 2 every sweep rejected: the models, the evaluation and the report still build


@pytest.mark.slow
def test_workflow_with_every_sweep_rejected_builds_and_says_why(tmp_path):
    import html

    from test_hardening import config_file, copy_project, snakemake, tree_hashes

    proj = copy_project(tmp_path / "proj")
    raw = make_raw(proj / "raw" / "lab" / "lab")
    doc = yaml.safe_load((raw / "session.yaml").read_text())
    doc["channels"]["1"] = "nsoe"  # a typo in a role: every sweep is rejected at ingest
    (raw / "session.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    before = tree_hashes(raw)
    snakemake(proj, f"--configfile={config_file(proj, 'raw/lab')}", "all")
    d = proj / "derived" / "lab"
    for f in ("pattern_db.h5", "models/dominance.h5", "models/dominance_seed.h5",
              "evaluation.csv"):
        assert (d / f).is_file(), f
    ev = json.loads((d / "evaluation.json").read_text())
    assert ev["rows"] == [] and ev["no_data"].startswith("no data: ")
    page = html.unescape((proj / "reports" / "index.html").read_text())
    assert "Evaluation: no data: " in page and "Dominance model: no data: " in page
    meta = json.loads((d / "models" / "dominance.json").read_text())["meta"]
    assert meta["no_data"].startswith("no data: ")
    table = page[page.index("<h4>Rejected sweeps"):]
    table = table[:table.index("</table>")]
    n = len(doc["sweeps"])
    assert table.count("channels['1']: expected a coil role among") == n
    assert tree_hashes(raw) == before
