"""One ``snakemake all`` over every real recording in ../shared/data/real/ema/, shared by the
real-data tests (tests/test_real_sessions.py: head correction and parameters;
tests/test_tokens_real.py: token tables).

A session per recording, as a lab would write it (format, channel roles, reference method,
phone set, ``video: none``), in a temporary raw folder beside copies of the files (a session
names files inside its own folder; nothing is copied into the project). EMU's session names
its own phone-set file (``phones.yaml``, a copy of the built-in German SAMPA set): the test of
re-segmentation after an edited phone set touches it.
"""

import shutil

import yaml

AG501_ROLES = {1: "ear_right", 2: "ear_left", 3: "nose", 4: "jaw", 5: "tongue_dorsum",
               6: "tongue_blade", 7: "tongue_tip", 8: "upper_lip", 9: "lower_lip"}

#: speaker -> (folder under ema/, session document without 'speaker')
SESSIONS = {
    "haskins_f01": ("haskins_mview", {
        "format": "mview", "channels": {"ML": "lip_corner"}, "video": "none",
        "phones": "en_arpabet",
        "reference": {"method": "none", "frame": "Haskins IEEE corpus: already head-corrected "
                      "(occlusal plane, x anterior, z superior)"},
        "sweeps": [{"id": "F01_B01_S01_R01_N", "kind": "other",
                    "file": "F01_B01_S01_R01_N.mat"}]}),
    "emu_0020": ("emu_ssff", {
        "format": "ssff", "channels": {}, "video": "none", "phones": "phones.yaml",
        "reference": {"method": "none", "frame": "EMU demo database: already head-corrected"},
        "sweeps": [{"id": "prosody_0020", "kind": "other",
                    "file": "dfgspp_mo1_prosody_0020"}]}),
    "ag501_0023": ("ag501_ema2wav", {
        "format": "pos", "channels": AG501_ROLES, "video": "none",
        "reference": {"method": "rigid_3d", "sensors": ["ear_right", "ear_left", "nose"]},
        "sweeps": [{"id": "0023", "kind": "other", "file": "0023.pos"}]}),
    "mocha_fsew0": ("mocha_fsew0", {
        "format": "est", "channels": {}, "video": "none", "phones": "en_mocha",
        "sweeps": [{"id": "fsew0_001", "kind": "other", "file": "fsew0_001.ema",
                    "labels": "fsew0_001.lab"}]}),
    "ndi_example3": ("ndi_wave", {
        "format": "ndi_tsv", "channels": {}, "video": "none",
        "reference": {"method": "none", "frame": "unknown: the example documents no sensor "
                      "placement"},
        "sweeps": [{"id": "Example3", "kind": "other", "file": "Example3.tsv"}]}),
}

#: the fit kept short: one utterance per speaker, the fits are underdetermined anyway
CONFIG = {"raw": "realraw", "demo": {"enabled": False},
          "fit": {"starts": 2, "random_search_iterations": 50, "random_search_seconds": 1}}


def write_sessions(real_dir, raw, skip):
    """Copies of the real files and one session.yaml per speaker under ``raw``; ``skip(msg)``
    when a folder is absent."""
    from pipeline.phonesets import phoneset_path

    for spk, (sub, doc) in SESSIONS.items():
        src = real_dir / "ema" / sub
        if not src.is_dir():
            skip(f"{src} not present")
        dst = raw / spk
        shutil.copytree(src, dst)
        if doc.get("phones") == "phones.yaml":
            shutil.copy(phoneset_path("de_sampa"), dst / "phones.yaml")
        (dst / "session.yaml").write_text(yaml.safe_dump({"speaker": spk, **doc},
                                                         sort_keys=False))
    return raw


def run_all(proj, real_dir, skip, snakemake):
    """Sessions under ``proj/realraw``, then ``snakemake all`` on them; returns ``proj``."""
    write_sessions(real_dir, proj / "realraw", skip)
    (proj / "real.yaml").write_text(yaml.safe_dump(CONFIG))
    snakemake(proj, "--configfile=real.yaml", "all", timeout=1500)
    return proj
