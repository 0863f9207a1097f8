"""Phone sets: phone labels -> visemes, from data files chosen per session (``phones:``).

A phone set file (YAML, ``pipeline/phonesets/<name>.yaml`` or a file in the session folder)
names its consonant and vowel visemes and the labels of each:

- ``consonants``/``vowels``: ``{id: {description, phones: [labels]}}``, in table order;
- ``split``: labels that give two visemes, each taking half the phone (diphthongs,
  affricates);
- ``transparent``: labels with no viseme of their own (/h/, glottal stop): no target, and in
  a chain their time becomes part of the neighbours' transition;
- ``pauses``: labels of silence (the neutral position; dominance 1 in equation 2);
- ``aliases``: label -> another label of the set;
- ``case``: ``upper``/``lower`` (labels are matched after that case change), and
  ``strip_stress_digits`` (ARPAbet: ``AH0`` -> ``AH`` when ``AH0`` itself is not listed).

``lookup: inventory`` instead uses the German SAMPA/IPA mapping of ``pipeline.inventory``
(its 9 consonant and 15 vowel visemes). Labels a set does not know are *unmapped*: callers
list them (the segment step records them per sweep, the report shows them).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.errors import ConfigError, InputError

PAUSE = "pause"
DATA = Path(__file__).resolve().parent / "phonesets"
DEFAULT = "de_sampa"


@dataclass(frozen=True)
class PhoneSet:
    name: str
    language: str
    consonants: tuple  # viseme ids, table order
    vowels: tuple
    descriptions: dict = field(default_factory=dict, compare=False)
    table: dict = field(default_factory=dict, compare=False)  # label -> tuple of viseme ids
    case: str = ""
    strip_stress_digits: bool = False
    use_inventory: bool = False
    source: str = ""

    @property
    def visemes(self) -> tuple:
        return self.consonants + self.vowels

    def is_consonant(self, v: str) -> bool:
        return v in self.consonants

    def is_vowel(self, v: str) -> bool:
        return v in self.vowels

    def kind(self, v: str) -> str:
        """``C``, ``V``, ``pause`` or ``other`` of a viseme id."""
        if v == PAUSE:
            return "pause"
        return "C" if v in self.consonants else "V" if v in self.vowels else "other"

    def lookup(self, label: str):
        """Viseme ids of a label: a list (``[]`` transparent, ``["pause"]``), or None when
        the set does not know it."""
        if self.use_inventory:
            from pipeline.inventory import phone_to_visemes

            try:
                return phone_to_visemes(label)
            except InputError:
                return None
        s = label.strip()
        s = s.upper() if self.case == "upper" else s.lower() if self.case == "lower" else s
        if s in self.table:
            return list(self.table[s])
        if self.strip_stress_digits and s[-1:].isdigit():
            base = s.rstrip("0123456789")
            if base in self.table:
                return list(self.table[base])
        return None

    def to_visemes(self, label: str, source="<phones>", where: str = "") -> list:
        """:meth:`lookup` that raises InputError for unknown labels."""
        v = self.lookup(label)
        if v is None:
            raise InputError(source, where or f"phone {label!r}",
                             f"a phone of the phone set {self.name!r} (docs/INVENTORY.md)",
                             repr(label))
        return v


def _german() -> PhoneSet:
    from pipeline.inventory import CONSONANTS, CONSONANT_IDS, VOWELS, VOWEL_IDS

    desc = {c: CONSONANTS[c][0] for c in CONSONANT_IDS}
    desc.update({v: f"/{VOWELS[v][0]}/" for v in VOWEL_IDS})
    return desc


def _from_doc(doc: dict, source: str) -> PhoneSet:
    def need(key, typ):
        if not isinstance(doc.get(key), typ):
            raise ConfigError(f"{source}: {key!r}: expected a {typ.__name__}, found "
                              f"{type(doc.get(key)).__name__}")
        return doc[key]

    name = str(doc.get("name") or Path(source).stem)
    language = str(doc.get("language", ""))
    if doc.get("lookup") == "inventory":
        from pipeline.inventory import CONSONANT_IDS, VOWEL_IDS

        return PhoneSet(name, language or "de", CONSONANT_IDS, VOWEL_IDS, _german(), {},
                        use_inventory=True, source=source)
    case = str(doc.get("case", ""))
    norm = (str.upper if case == "upper" else str.lower if case == "lower" else str)
    table, desc = {}, {}

    def add(label, vis, where):
        key = norm(str(label).strip())
        if key in table and table[key] != tuple(vis):
            raise ConfigError(f"{source}: {where}: label {label!r} is already mapped to "
                              f"{list(table[key])}")
        table[key] = tuple(vis)

    groups = {}
    for cls in ("consonants", "vowels"):
        groups[cls] = need(cls, dict)
        for vid, spec in groups[cls].items():
            spec = spec or {}
            desc[vid] = str(spec.get("description", ""))
            for lab in spec.get("phones", []) or []:
                add(lab, (vid,), f"{cls}.{vid}")
    known = set(groups["consonants"]) | set(groups["vowels"])
    for lab, vis in (doc.get("split") or {}).items():
        bad = [v for v in vis if v not in known]
        if len(vis) != 2 or bad:
            raise ConfigError(f"{source}: split.{lab}: expected two viseme ids of the set, "
                              f"found {vis}")
        add(lab, vis, f"split.{lab}")
    for lab in doc.get("transparent") or []:
        add(lab, (), "transparent")
    for lab in doc.get("pauses") or []:
        add(lab, (PAUSE,), "pauses")
    for lab, other in (doc.get("aliases") or {}).items():
        key = norm(str(other))
        if key not in table:
            raise ConfigError(f"{source}: aliases.{lab}: {other!r} is not a label of the set")
        add(lab, table[key], f"aliases.{lab}")
    return PhoneSet(name, language, tuple(groups["consonants"]), tuple(groups["vowels"]), desc,
                    table, case, bool(doc.get("strip_stress_digits", False)), False, source)


def builtin_names() -> list[str]:
    return sorted(p.stem for p in DATA.glob("*.yaml"))


@functools.lru_cache(maxsize=32)
def _load(path: str) -> PhoneSet:
    import yaml

    try:
        doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError) as e:
        raise ConfigError(f"{path}: expected a phone set file (YAML): {e}") from None
    if not isinstance(doc, dict):
        raise ConfigError(f"{path}: expected a phone set (a YAML mapping)")
    return _from_doc(doc, path)


def phoneset_path(spec: str | None = None, folder=None) -> Path:
    """The file of the phone set named ``spec``: a built-in name (``de_sampa``,
    ``en_arpabet``, ``en_mocha``) or a ``.yaml`` file relative to ``folder`` (the session's
    folder). The workflow lists it as an input of the segmenting job, so an edited phone set
    re-runs segmentation and everything after it."""
    spec = spec or DEFAULT
    if spec in builtin_names():
        return DATA / f"{spec}.yaml"
    if spec.endswith((".yaml", ".yml")) and folder is not None:
        from pipeline.session import resolve_inside

        return Path(resolve_inside(Path(folder), spec, "phones", Path(folder)))
    raise ConfigError(f"phones: {spec!r}: expected one of {builtin_names()} or a .yaml file "
                      f"in the session folder")


def load_phoneset(spec: str | None = None, folder=None) -> PhoneSet:
    """The phone set named ``spec`` (see :func:`phoneset_path`)."""
    return _load(str(phoneset_path(spec, folder)))


def session_phoneset(session) -> PhoneSet:
    """The phone set of a :class:`pipeline.session.Session` (``phones:``, default German)."""
    return load_phoneset(session.doc.get("phones"), session.folder)
