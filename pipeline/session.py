"""Session files and the sweep sheet.

A raw folder holds one ``session.yaml`` (schema: ``schemas/session.schema.yaml``) per speaker.
The sweep sheet lists, per sweep, a path-safe id (the workflow's wildcard), the kind, the
pattern and the raw files that make it up. Paths in a session file are relative to its folder
and may not leave it.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

from pipeline.config import _load_yaml, validate
from pipeline.errors import ConfigError

SAFE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
SESSION_FILE = "session.yaml"


def safe_sweep_id(raw_id: str) -> str:
    """A path- and shell-safe id for a sweep. Safe ids pass unchanged; others get their unsafe
    characters replaced and a short hash of the original appended, so distinct ids stay distinct."""
    if SAFE_ID.match(raw_id) and raw_id not in (".", ".."):
        return raw_id
    slug = re.sub(r"[^A-Za-z0-9_.-]+", "_", raw_id).strip("._-")[:40] or "sweep"
    return f"{slug}~{hashlib.sha256(raw_id.encode()).hexdigest()[:8]}".replace("~", "_h")


@functools.lru_cache(maxsize=64)
def _resolved(folder: str) -> Path:
    return Path(folder).resolve()


def check_relative(rel: str, what: str, source) -> None:
    """Refuse absolute paths and paths whose ``..`` parts leave the folder (lexically; links
    are checked by :func:`resolve_inside` where a file is used)."""
    if _absolute(rel):
        raise ConfigError(f"{source}: {what} {rel!r}: expected a path relative to the session "
                          f"folder, found an absolute path")
    norm = os.path.normpath(rel.replace("\\", "/"))
    if norm == ".." or norm.startswith("../"):
        raise ConfigError(f"{source}: {what} {rel!r}: expected a path inside the session "
                          f"folder, found one that leaves it")


def _absolute(rel: str) -> bool:
    """Absolute here or on Windows (a session file may come from either)."""
    return (os.path.isabs(rel) or rel.startswith(("/", "\\"))
            or (len(rel) > 1 and rel[1] == ":" and rel[0].isascii() and rel[0].isalpha()))


@functools.lru_cache(maxsize=256)
def _resolved_sub(folder: str, sub: str) -> str:
    return str((Path(folder) / sub).resolve())


@functools.lru_cache(maxsize=4096)
def _leaves(folder: str, rel: str) -> bool:
    # cached, and the sub-folder resolved once: the workflow checks every sweep's labels and
    # video, and each resolve() is a system call per path component
    parts = rel.replace("\\", "/").split("/")
    if ".." in parts or "" in parts[:-1] or not parts[-1]:
        return not (Path(folder) / rel).resolve().is_relative_to(_resolved(folder))
    target = os.path.join(_resolved_sub(folder, "/".join(parts[:-1]) or "."), parts[-1])
    if os.path.islink(target):
        target = os.path.realpath(target)
    return not Path(target).is_relative_to(_resolved(folder))


def resolve_inside(folder: Path, rel: str, what: str, source) -> Path:
    """``folder/rel``, refusing absolute paths and any path that leaves ``folder`` (also
    through a symbolic link)."""
    if _absolute(rel):
        raise ConfigError(f"{source}: {what} {rel!r}: expected a path relative to the session "
                          f"folder, found an absolute path")
    if _leaves(os.path.abspath(folder), rel):  # absolute: the cache must not see a cwd change
        raise ConfigError(f"{source}: {what} {rel!r}: expected a path inside {folder}, "
                          f"found one that leaves it")
    return Path(folder) / rel


@dataclass
class Session:
    path: Path
    doc: dict
    _index: tuple | None = field(default=None, init=False, repr=False, compare=False)
    _folder: tuple | None = field(default=None, init=False, repr=False, compare=False)

    @property
    def folder(self) -> Path:
        # kept while ``path`` is the same object: readers ask for it several times a sweep
        if self._folder is None or self._folder[0] is not self.path:
            self._folder = (self.path, self.path.parent)
        return self._folder[1]

    @property
    def speaker(self) -> str:
        return self.doc["speaker"]

    @property
    def format(self) -> str:
        return self.doc["format"]

    def sweep_entry(self, sweep_id: str) -> dict:
        """The session's entry for a (safe) sweep id."""
        sweeps = self.doc["sweeps"]
        if self._index is None or self._index[0] is not sweeps or self._index[1] != len(sweeps):
            index = {}
            for s in sweeps:
                index.setdefault(safe_sweep_id(s["id"]), s)  # the first, as the sheet has it
            self._index = (sweeps, len(sweeps), index)
        s = self._index[2].get(sweep_id)
        if s is not None:
            return s
        raise ConfigError(f"{self.path}: no sweep with id {sweep_id!r}")


_SESSIONS: dict = {}


def load_session(path) -> Session:
    """The validated session file. Cached per process by path, size and modification time:
    the stages of one sweep's job (``process-sweep``) each load it, the fork server loads the
    workflow's sessions once for all its jobs, and parsing plus validating a 137-sweep session
    costs ~25 ms. Each caller gets its own copy of the cached document."""
    path = Path(path)
    try:
        st = path.stat()
        key = (os.path.abspath(path), st.st_size, st.st_mtime_ns)
    except OSError:
        key = None
    if key is not None and key in _SESSIONS:
        return Session(path, _copy_plain(_SESSIONS[key]))
    session = _load_session(path)
    if key is not None:
        if len(_SESSIONS) >= 16:  # a workflow has one session per speaker
            _SESSIONS.pop(next(iter(_SESSIONS)))
        _SESSIONS[key] = _copy_plain(session.doc)
    return session


def _copy_plain(x):
    """A copy of a YAML document (dicts and lists of scalars), several times faster than
    ``copy.deepcopy``, which keeps a memo for shared and cyclic objects a YAML file has none of."""
    if isinstance(x, dict):
        return {k: _copy_plain(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_copy_plain(v) for v in x]
    return x  # str, int, float, bool, None, dates: immutable


def _load_session(path: Path) -> Session:
    doc = _load_yaml(path)
    validate(doc, "session", str(path))
    check_channel_roles(doc, path)
    check_patterns(doc, path)
    seen = {}
    for i, s in enumerate(doc["sweeps"]):
        sid = safe_sweep_id(s["id"])
        if sid in seen:
            raise ConfigError(f"{path}: sweeps[{i}] id {s['id']!r}: expected a unique sweep id, "
                              f"it repeats sweeps[{seen[sid]}]")
        seen[sid] = i
        if doc["format"] == "ag100":
            if "number" not in s:
                raise ConfigError(f"{path}: sweeps[{i}] ({s['id']!r}): expected 'number' "
                                  f"(the AG100 sweep number NN)")
            if not (s.get("study") or doc.get("format_options", {}).get("study")):
                raise ConfigError(f"{path}: sweeps[{i}]: expected 'study' here or in "
                                  f"format_options (the AG100 file prefix)")
        elif "file" not in s:
            raise ConfigError(f"{path}: sweeps[{i}] ({s['id']!r}): expected 'file'")
        for key in ("file", "labels", "video", "study"):
            if key in s:
                check_relative(s[key], f"sweeps[{i}].{key}", path)
    return Session(path, doc)


#: Roles that several channels may share (unused or unnamed coils).
SHARED_ROLES = ("other",)


def check_channel_roles(doc: dict, source) -> None:
    """Refuse a channel map that gives one coil role to two channels: every stage reads a
    role from one coil, and which of the two it would be is an accident of the file's
    order (jaw height read from the lower-lip coil)."""
    first: dict = {}
    for key, role in (doc.get("channels") or {}).items():
        role = str(role)
        if role in first and role not in SHARED_ROLES:
            raise ConfigError(f"{source}: channels: role {role!r} given to channel {first[role]!r} "
                              f"and to channel {key!r}: expected each coil role on one channel")
        first.setdefault(role, key)


def check_patterns(doc: dict, source) -> None:
    """Refuse a pattern id the inventory does not have (docs/INVENTORY.md), naming the sweep
    and the valid ids: its targets could not enter the pattern database."""
    from pipeline.inventory import CONSONANT_IDS, PATTERN_IDS, VOWEL_IDS

    valid = set(PATTERN_IDS)
    for i, s in enumerate(doc.get("sweeps") or []):
        pat = s.get("pattern")
        if pat and pat not in valid:  # empty: the labels or the kinematics decide
            raise ConfigError(f"{source}: sweeps[{i}] ({s.get('id')!r}) pattern {pat!r}: "
                              f"expected a pattern id <consonant>-<vowel> of the inventory "
                              f"(consonants {', '.join(CONSONANT_IDS)}; vowels "
                              f"{', '.join(VOWEL_IDS)}; e.g. p-a, k-uh)")


@functools.lru_cache(maxsize=256)
def _study_base(folder: str, study: str, source: str) -> Path:
    """:func:`resolve_inside` of an AG100 study name, once per session folder (every sweep of
    a study shares it; its check of links is cached as well)."""
    return resolve_inside(Path(folder), study, "study", source)


def ag100_files(session: Session, entry: dict) -> dict[str, Path]:
    """The AG100 files of one sweep: coords 0NN/1NN, tilt TNN/UNN, protocol PRT (docs/FORMATS.md).

    Returned whether they exist or not; readers decide which are required.
    """
    study = entry.get("study") or session.doc.get("format_options", {}).get("study")
    nn = f"{int(entry['number']):02d}"
    base = _study_base(str(session.folder), study, str(session.path)) \
        if isinstance(study, str) else resolve_inside(session.folder, study, "study", session.path)
    return {
        "coords_1_5": base.with_name(f"{base.name}.0{nn}"),
        "coords_6_10": base.with_name(f"{base.name}.1{nn}"),
        "tilt_1_5": base.with_name(f"{base.name}.T{nn}"),
        "tilt_6_10": base.with_name(f"{base.name}.U{nn}"),
        "protocol": base.with_name(f"{base.name}.PRT"),
    }


def link_leaves(folder, path) -> bool:
    """True when ``path`` is a symbolic link whose target lies outside ``folder`` (the
    files a sweep's name derives from, such as AG100's ``STUDY.0NN``, are not paths of the
    session file and are checked here, where they are read)."""
    return os.path.islink(path) and not Path(os.path.realpath(path)).is_relative_to(
        _resolved(os.path.abspath(folder)))


def refuse_link_out(session: Session, path, what: str) -> None:
    """InputError for a raw file that is a link out of the session folder."""
    if link_leaves(session.folder, path):
        from pipeline.errors import InputError

        raise InputError(path, what, f"a file inside {session.folder} (links that leave the "
                         f"session folder are refused)",
                         f"a symbolic link to {os.path.realpath(path)}")


def duplicate_of(session: Session, entry: dict) -> str | None:
    """The id of an earlier sweep of the session that names the same recording (AG100 study
    and number, or file) as ``entry``, else None: a copied session line. Paths are compared
    resolved (``./DEMOA`` and ``DEMOA``, or a link to the same file, are one recording)."""
    folder = os.path.abspath(session.folder)

    def key(e):
        if session.format == "ag100":
            study = e.get("study") or session.doc.get("format_options", {}).get("study")
            return ("ag100", _resolved_sub(folder, str(study)), int(e["number"]))
        return ("file", _resolved_sub(folder, str(e["file"])))

    mine = key(entry)
    for e in session.doc["sweeps"]:
        if e is entry or e["id"] == entry["id"]:
            return None
        if key(e) == mine:
            return e["id"]
    return None


def sweep_inputs(session: Session, entry: dict, existing_only: bool = True) -> list[Path]:
    """Raw files a sweep's ingest reads (for the workflow's input lists)."""
    if session.format == "ag100":
        files = list(ag100_files(session, entry).values())
    else:
        files = [resolve_inside(session.folder, entry["file"], "file", session.path)]
        if session.format == "ssff":
            # SSFF sweeps are one file per coil: <stem>.<track>; the reader takes the stem
            stem = files[0]
            files = sorted(stem.parent.glob(stem.name + ".*")) or files
    if existing_only:
        # a link out of the folder is the reader's to refuse (the sweep is rejected)
        files = [f for f in files if os.path.exists(f) and not link_leaves(session.folder, f)]
    return files


def sweep_sheet(session: Session) -> list[dict]:
    """One row per sweep: id (safe), raw_id, kind, pattern, labels, video (paths or None)."""
    rows = []
    for s in session.doc["sweeps"]:
        rows.append({
            "speaker": session.speaker,
            "sweep": safe_sweep_id(s["id"]),
            "raw_id": s["id"],
            "kind": s.get("kind", "pattern"),
            "pattern": s.get("pattern", ""),
            "labels": str(resolve_inside(session.folder, s["labels"], "labels", session.path))
            if s.get("labels") else None,
            "video": str(resolve_inside(session.folder, s["video"], "video", session.path))
            if s.get("video") else None,
        })
    return rows


def find_sessions(raw) -> list[Path]:
    """``raw/session.yaml``, or ``raw/*/session.yaml`` (one per speaker), sorted."""
    raw = Path(raw)
    if (raw / SESSION_FILE).exists():
        found = [raw / SESSION_FILE]
    else:
        found = sorted(raw.glob(f"*/{SESSION_FILE}"))
    for p in found:
        check_utf8_path(p.parent, "speaker folder")
    return found


def check_utf8_path(path, what: str) -> None:
    """Refuse a path whose name is not UTF-8 (Python holds the undecodable bytes as lone
    surrogates): its outputs' names, Snakemake's lock and the report could not be written."""
    try:
        str(path).encode("utf-8")
    except UnicodeEncodeError:
        raise ConfigError(f"{os.fsencode(path)!r}: {what}: expected a UTF-8 name, found bytes "
                          f"that are not UTF-8 (rename the folder)") from None
