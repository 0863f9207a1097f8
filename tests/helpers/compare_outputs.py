"""Compare two workflow output trees, and check that every output records its provenance.

    python tests/helpers/compare_outputs.py DIR_A DIR_B [--digits N] [--json OUT]
    python tests/helpers/compare_outputs.py --provenance DIR

``DIR_A``/``DIR_B`` are two ``derived/`` folders built from the same raw data (two local runs, or
a local and a SLURM run). HDF5 files are compared by content (every group, dataset, dtype,
shape, value and attribute; NaN equals NaN), not by bytes: HDF5 stores object timestamps, so
two identical builds differ in a few bytes. JSON files are compared as parsed documents, other
files (CSV) byte for byte. Values named in ``VOLATILE`` (wall-clock times) are left out; with
``--digits N`` floats are compared after rounding to N significant digits (default: exact).
See docs/REPRODUCIBILITY.md.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import sys
from pathlib import Path

#: keys (HDF5 attributes, JSON object keys, at any depth) that hold wall-clock measurements
VOLATILE = frozenset({"time_s", "cpu_s", "elapsed_s", "wall_time_s", "created", "created_utc"})

#: provenance keys every output must carry (pipeline.steps._common.step_info)
PROVENANCE_KEYS = ("code_version", "config_hash", "inputs")


def sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _round(x: float, digits: int | None) -> float:
    if digits is None or not math.isfinite(x) or x == 0.0:
        return x
    return round(x, digits - 1 - int(math.floor(math.log10(abs(x)))))


def canonical(value, digits: int | None = None, drop=VOLATILE):
    """A JSON-like value with volatile keys removed, floats rounded, JSON strings parsed."""
    if isinstance(value, dict):
        return {str(k): canonical(v, digits, drop) for k, v in sorted(value.items())
                if str(k) not in drop}
    if isinstance(value, (list, tuple)):
        return [canonical(v, digits, drop) for v in value]
    if isinstance(value, bytes):
        value = value.decode("utf-8", "replace")
    if isinstance(value, str):
        s = value.strip()
        if s[:1] in "{[":  # attributes like info_json hold JSON documents
            try:
                return canonical(json.loads(s), digits, drop)
            except ValueError:
                pass
        return value
    if isinstance(value, float):
        return "NaN" if math.isnan(value) else _round(value, digits)
    return value


def _array_digest(arr, digits: int | None) -> str:
    """SHA-256 of a dataset's values (NaN-canonical; rounded when ``digits``)."""
    import numpy as np

    a = np.asarray(arr)
    if a.dtype.kind == "f":
        a = a.astype(float, copy=True)
        if digits is not None:
            with np.errstate(divide="ignore", invalid="ignore"):
                mag = np.where(np.isfinite(a) & (a != 0), np.floor(np.log10(np.abs(a))), 0)
            scale = 10.0 ** (digits - 1 - mag)
            a = np.where(np.isfinite(a), np.round(a * scale) / scale, a)
        a[np.isnan(a)] = np.nan  # one NaN bit pattern
        return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()
    if a.dtype.kind in "OSU":
        return hashlib.sha256(json.dumps(canonical(a.tolist(), digits)).encode()).hexdigest()
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def h5_content(path, digits: int | None = None) -> dict:
    """``{"/name": description}`` of every group, dataset and attribute of an HDF5 file."""
    import h5py
    import numpy as np

    out = {}

    def attrs(name, obj):
        for k, v in obj.attrs.items():
            if k in VOLATILE:
                continue
            v = v.tolist() if isinstance(v, np.ndarray) else (v.item() if hasattr(v, "item") else v)
            out[f"{name}@{k}"] = canonical(v, digits)

    with h5py.File(path, "r") as f:
        attrs("/", f)

        def visit(name, obj):
            key = "/" + name
            if isinstance(obj, h5py.Dataset):
                out[key] = {"dtype": str(obj.dtype), "shape": list(obj.shape),
                            "values": _array_digest(obj[()], digits)}
            else:
                out[key] = "group"
            attrs(key, obj)

        f.visititems(visit)
    return out


def compare_file(a: Path, b: Path, digits: int | None = None) -> dict:
    """``{"bytes_equal", "content_equal", "differences"}`` for one pair of files."""
    res = {"bytes_equal": sha256(a) == sha256(b)}
    if res["bytes_equal"]:
        return dict(res, content_equal=True, differences=[])
    suffix = a.suffix.lower()
    if suffix in (".h5", ".hdf5"):
        ca, cb = h5_content(a, digits), h5_content(b, digits)
        diff = sorted(k for k in set(ca) | set(cb) if ca.get(k) != cb.get(k))
    elif suffix == ".json":
        ca = canonical(json.loads(a.read_text(encoding="utf-8")), digits)
        cb = canonical(json.loads(b.read_text(encoding="utf-8")), digits)
        diff = _json_diff(ca, cb)
    else:
        diff = ["<bytes>"]
    return dict(res, content_equal=not diff, differences=diff)


def _json_diff(a, b, where="") -> list:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += _json_diff(a.get(k), b.get(k), f"{where}/{k}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        out = []
        for i, (x, y) in enumerate(zip(a, b)):
            out += _json_diff(x, y, f"{where}[{i}]")
        return out
    return [] if a == b else [where or "/"]


def output_files(root: Path, patterns=("**/*.h5", "**/*.json", "**/*.csv")) -> list[str]:
    return sorted({str(p.relative_to(root)) for pat in patterns for p in root.glob(pat)
                   if p.is_file()})


def _forgive_volatile_inputs(files: dict) -> None:
    """A recorded input hash may differ only because that input differs in volatile keys
    (a model file's wall time): such a difference is not one of content."""
    def same_content(path_in_record: str) -> bool:
        for rel, r in files.items():
            if path_in_record.endswith("/" + rel) or path_in_record == rel:
                return r["content_equal"]
        return False

    for _ in range(3):  # a chain of inputs settles in a few passes
        for r in files.values():
            if r["content_equal"]:
                continue
            rest = [d for d in r["differences"]
                    if not ("/inputs/" in d and same_content(d.split("/inputs/", 1)[1]))]
            if not rest and r["differences"]:
                r["differences"], r["content_equal"] = [], True


def compare_trees(dir_a, dir_b, digits: int | None = None) -> dict:
    """Every output of two trees: ``{"files": {rel: result}, "only_a", "only_b", "equal"}``."""
    dir_a, dir_b = Path(dir_a), Path(dir_b)
    fa, fb = set(output_files(dir_a)), set(output_files(dir_b))
    files = {rel: compare_file(dir_a / rel, dir_b / rel, digits) for rel in sorted(fa & fb)}
    _forgive_volatile_inputs(files)
    only_a, only_b = sorted(fa - fb), sorted(fb - fa)
    equal = not only_a and not only_b and all(r["content_equal"] for r in files.values())
    return {"files": files, "only_a": only_a, "only_b": only_b, "equal": equal,
            "n_files": len(files), "n_bytes_equal": sum(r["bytes_equal"] for r in files.values())}


def _provenance_of(path: Path):
    """The provenance record of one output file, or None when it has none."""
    suffix = path.suffix.lower()
    if suffix in (".h5", ".hdf5"):
        import h5py

        with h5py.File(path, "r") as f:
            for k in ("info_json", "meta_json", "attrs_json"):
                if k in f.attrs:
                    rec = json.loads(f.attrs[k])
                    if isinstance(rec, dict) and "code_version" in rec:
                        return rec
            for k in ("code_version", "config_hash"):
                if k in f.attrs:
                    return {kk: f.attrs[kk] for kk in f.attrs}
        return None
    if suffix == ".json":
        doc = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(doc, dict):
            return None
        for k in ("info", "meta", "provenance"):
            if isinstance(doc.get(k), dict) and "code_version" in doc[k]:
                return doc[k]
        return doc
    return None


def provenance_report(root) -> dict:
    """``{rel: [missing keys]}`` for every HDF5/JSON output (CSV files are listed as such)."""
    root = Path(root)
    out = {}
    for rel in output_files(root):
        p = root / rel
        if p.suffix.lower() == ".csv":
            out[rel] = ["<csv: no metadata; its provenance is its .h5 twin's>"]
            continue
        rec = _provenance_of(p)
        if rec is None:
            out[rel] = list(PROVENANCE_KEYS)
            continue
        missing = [k for k in PROVENANCE_KEYS if k not in rec]
        # the aggregates record their input as a path + hash pair instead of an 'inputs' map
        if "inputs" in missing and any(k.endswith("_sha256") for k in rec):
            missing.remove("inputs")
        out[rel] = missing
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dirs", nargs="*", type=Path)
    ap.add_argument("--digits", type=int, default=None,
                    help="compare floats after rounding to this many significant digits")
    ap.add_argument("--provenance", type=Path, help="report which outputs lack provenance")
    ap.add_argument("--json", type=Path, help="write the full result here")
    args = ap.parse_args(argv)
    if args.provenance:
        rep = provenance_report(args.provenance)
        lacking = {k: v for k, v in rep.items() if v}
        for k, v in lacking.items():
            print(f"{k}: lacks {', '.join(v)}")
        print(f"{len(rep) - len(lacking)} of {len(rep)} outputs record code version, "
              "config hash and input hashes")
        if args.json:
            args.json.write_text(json.dumps(rep, indent=1))
        return 0
    if len(args.dirs) != 2:
        ap.error("give two folders to compare (or --provenance DIR)")
    res = compare_trees(*args.dirs, digits=args.digits)
    for rel, r in res["files"].items():
        if not r["content_equal"]:
            print(f"DIFFERENT {rel}: {', '.join(r['differences'][:8])}")
    for rel in res["only_a"]:
        print(f"only in {args.dirs[0]}: {rel}")
    for rel in res["only_b"]:
        print(f"only in {args.dirs[1]}: {rel}")
    print(f"{res['n_files']} files compared: {res['n_bytes_equal']} byte-identical, "
          f"{sum(r['content_equal'] for r in res['files'].values())} identical in content"
          f"{'' if args.digits is None else f' (floats to {args.digits} significant digits)'}; "
          f"{'EQUAL' if res['equal'] else 'DIFFERENT'}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0 if res["equal"] else 1


if __name__ == "__main__":
    sys.exit(main())
