"""The pattern database (seed 2.3): container and HDF5 form.

For every parameter, two 9 x 15 tables indexed ``[consonant, vowel]`` in the order of
``inventory.CONSONANT_IDS`` and ``inventory.VOWEL_IDS``, in normalised units:

- ``P_CV[param][c, v]`` = P(C|V): the consonant's target in the context of the vowel;
- ``P_VC[param][c, v]`` = P(V|C): the vowel's target in the context of the consonant.

A pattern that was not recorded, or whose sweep was rejected, is a hole: NaN in both tables,
``present[c, v]`` False and a reason in ``holes``. The chains the targets were measured in are
the CVCVCVCV patterns; the targets are the consonant and vowel of syllable ``syllable``.

Built by ``pipeline.patterns``; read by the models, the fit, the evaluation and the report.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np

from pipeline.atomic import atomic_path
from pipeline.errors import InputError
from pipeline.inventory import CONSONANT_IDS, PARAMETERS, VOWEL_IDS

SHAPE = (len(CONSONANT_IDS), len(VOWEL_IDS))


@dataclass
class PatternDB:
    speaker: str
    P_CV: dict  # param -> (9, 15) float, normalised
    P_VC: dict  # param -> (9, 15) float, normalised
    present: np.ndarray  # (9, 15) bool
    syllable: int = 3
    holes: dict = field(default_factory=dict)  # pattern id -> reason
    raw_CV: dict = field(default_factory=dict)  # param -> (9, 15) raw units (before normalising)
    raw_VC: dict = field(default_factory=dict)
    time_CV: dict = field(default_factory=dict)  # param -> (9, 15) target time in s in its sweep
    time_VC: dict = field(default_factory=dict)
    sweep: np.ndarray | None = None  # (9, 15) str: sweep id the pattern came from
    flags: np.ndarray | None = None  # (9, 15) str: QC flags, ';'-separated
    attrs: dict = field(default_factory=dict)  # normalisation hash, code version, ...

    def __post_init__(self):
        self.present = np.asarray(self.present, dtype=bool)
        if self.sweep is None:
            self.sweep = np.full(SHAPE, "", dtype=object)
        if self.flags is None:
            self.flags = np.full(SHAPE, "", dtype=object)
        for p in PARAMETERS:
            for tab in (self.P_CV, self.P_VC):
                if p not in tab:
                    tab[p] = np.full(SHAPE, np.nan)
                tab[p] = np.asarray(tab[p], dtype=float)
                if tab[p].shape != SHAPE:
                    raise ValueError(f"{p}: table must be {SHAPE}, got {tab[p].shape}")

    @property
    def parameters(self) -> tuple[str, ...]:
        return PARAMETERS

    def targets(self, param: str):
        """The measured targets as flat arrays for the fit: ``(c_idx, v_idx, role, value)``
        with role 0 = consonant (P(C|V)) and 1 = vowel (P(V|C)); NaNs left out."""
        ci, vi = np.nonzero(self.present)
        cv = self.P_CV[param][ci, vi]
        vc = self.P_VC[param][ci, vi]
        c_idx = np.concatenate([ci, ci])
        v_idx = np.concatenate([vi, vi])
        role = np.concatenate([np.zeros_like(ci), np.ones_like(ci)])
        val = np.concatenate([cv, vc])
        ok = np.isfinite(val)
        return c_idx[ok], v_idx[ok], role[ok], val[ok]


def save_pattern_db(path, db: PatternDB) -> None:
    import h5py

    sdt = h5py.string_dtype("utf-8")
    with atomic_path(path, suffix=".tmp.h5") as tmp:
        with h5py.File(tmp, "w", track_order=True) as f:
            f.attrs["format"] = "massy-pattern-db"
            f.attrs["format_version"] = 1
            f.attrs["speaker"] = db.speaker
            f.attrs["syllable"] = int(db.syllable)
            f.attrs["attrs_json"] = json.dumps(db.attrs, sort_keys=True, default=str)
            f.attrs["holes_json"] = json.dumps(db.holes, sort_keys=True)
            f.create_dataset("consonants", data=np.array(CONSONANT_IDS, dtype=sdt))
            f.create_dataset("vowels", data=np.array(VOWEL_IDS, dtype=sdt))
            f.create_dataset("present", data=db.present.astype(np.uint8))
            f.create_dataset("sweep", data=np.array(db.sweep, dtype=sdt))
            f.create_dataset("flags", data=np.array(db.flags, dtype=sdt))
            for group, tabs in (("P_CV", db.P_CV), ("P_VC", db.P_VC), ("raw_CV", db.raw_CV),
                                ("raw_VC", db.raw_VC), ("time_CV", db.time_CV),
                                ("time_VC", db.time_VC)):
                g = f.create_group(group, track_order=True)
                g.attrs["dims"] = "consonant, vowel"
                g.attrs["units"] = {"P_CV": "normalised", "P_VC": "normalised",
                                    "time_CV": "s", "time_VC": "s"}.get(group, "raw (see normalisation)")
                for p in PARAMETERS:
                    if p in tabs:
                        g.create_dataset(p, data=np.asarray(tabs[p], dtype=float))


def load_pattern_db(path) -> PatternDB:
    import h5py

    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise InputError(path, "file", "a pattern database (HDF5)", str(e)) from None
    with f:
        if f.attrs.get("format") != "massy-pattern-db":
            raise InputError(path, "attribute 'format'", "'massy-pattern-db'",
                             repr(f.attrs.get("format")))
        dec = lambda a: np.array([x.decode() if isinstance(x, bytes) else str(x)  # noqa: E731
                                  for x in a.ravel()], dtype=object).reshape(a.shape)
        if tuple(dec(f["consonants"][()])) != CONSONANT_IDS or tuple(dec(f["vowels"][()])) != VOWEL_IDS:
            raise InputError(path, "consonants/vowels", "the inventory's viseme order")
        tabs = {g: {p: f[g][p][()] for p in f[g]} for g in
                ("P_CV", "P_VC", "raw_CV", "raw_VC", "time_CV", "time_VC") if g in f}
        return PatternDB(
            speaker=str(f.attrs["speaker"]),
            P_CV=tabs["P_CV"], P_VC=tabs["P_VC"],
            present=f["present"][()].astype(bool),
            syllable=int(f.attrs["syllable"]),
            holes=json.loads(f.attrs["holes_json"]),
            raw_CV=tabs.get("raw_CV", {}), raw_VC=tabs.get("raw_VC", {}),
            time_CV=tabs.get("time_CV", {}), time_VC=tabs.get("time_VC", {}),
            sweep=dec(f["sweep"][()]), flags=dec(f["flags"][()]),
            attrs=json.loads(f.attrs["attrs_json"]),
        )
