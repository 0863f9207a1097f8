"""``python -m pipeline fetch-model --out resources/face_landmark.tflite``: the face-mesh model.

The file ships inside the PyPI wheel ``mediapipe==0.10.21`` (docs/LIPWIDTH.md). The wheel
is downloaded with pip into a temporary folder (never installed: it would replace OpenCV), the
one file is taken out with zipfile, its SHA-256 checked, and written atomically.

When the download fails (no network, no wheel for this platform) the step does not fail the
workflow: it writes at ``--out`` a small JSON marker ``{"unavailable": reason}``; the lipwidth
step recognises it and falls back to the colour method. ``--strict`` exits non-zero instead.
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

from pipeline.steps._common import log, setup_logging

WHEEL = "mediapipe==0.10.21"
MEMBER = "mediapipe/modules/face_landmark/face_landmark.tflite"
SHA256 = "1055cb9d4a9ca8b8c688902a3a5194311138ba256bcc94e336d8373a5f30c814"
SIZE_BYTES = 1242398


def add_arguments(p):
    p.add_argument("--out", required=True, type=Path, help="where to write face_landmark.tflite")
    p.add_argument("--strict", action="store_true",
                   help="exit non-zero when the model cannot be had (default: write a marker)")
    p.add_argument("--wheel", type=Path, default=None,
                   help="use this already downloaded mediapipe wheel instead of pip download")


def extract_model(wheel_path) -> bytes:
    """The model's bytes from a mediapipe wheel, checked against the known SHA-256."""
    import hashlib
    import zipfile

    try:
        with zipfile.ZipFile(wheel_path) as z:
            data = z.read(MEMBER)
    except KeyError:
        raise RuntimeError(f"{wheel_path}: no {MEMBER} in the wheel") from None
    except zipfile.BadZipFile as e:
        raise RuntimeError(f"{wheel_path}: not a wheel (zip) file: {e}") from None
    digest = hashlib.sha256(data).hexdigest()
    if digest != SHA256:
        raise RuntimeError(f"{wheel_path}: {MEMBER} has SHA-256 {digest}, expected {SHA256}")
    return data


def download_wheel(folder: Path, timeout_s: float = 300.0) -> Path:
    """``pip download --no-deps mediapipe==0.10.21`` (binary, this platform) into ``folder``."""
    cmd = [sys.executable, "-m", "pip", "download", "--no-deps", WHEEL, "--only-binary=:all:",
           "--disable-pip-version-check", "-q", "-d", str(folder)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    wheels = sorted(folder.glob("mediapipe-*.whl"))
    if r.returncode != 0 or not wheels:
        tail = (r.stderr or r.stdout or "").strip().splitlines()[-3:]
        raise RuntimeError(f"pip download {WHEEL} failed (exit {r.returncode}): "
                           + " | ".join(tail))
    return wheels[0]


def fetch_face_model(out_path, wheel=None) -> Path:
    """Write the checked model file at ``out_path`` (raises RuntimeError when impossible)."""
    from pipeline.atomic import write_bytes

    out_path = Path(out_path)
    if wheel is not None:
        data = extract_model(wheel)
    else:
        with tempfile.TemporaryDirectory(prefix="mediapipe-wheel-") as tmp:
            data = extract_model(download_wheel(Path(tmp)))
    write_bytes(out_path, data)
    out_path.chmod(0o644)  # a model is data for everyone, not a private temporary file
    return out_path


def model_is_valid(path) -> bool:
    """True when ``path`` holds the checked model (not a marker, not a damaged file)."""
    from pipeline.atomic import sha256_file

    p = Path(path)
    return p.is_file() and p.stat().st_size == SIZE_BYTES and sha256_file(p) == SHA256


def ensure_model(path) -> Path:
    """The checked model at ``path``, fetched first when absent (for tests and benchmarks).

    Raises RuntimeError with the reason when it cannot be had.
    """
    if not model_is_valid(path):
        fetch_face_model(path)
    return Path(path)


def write_unavailable(out_path, reason: str) -> None:
    from pipeline.atomic import write_text

    write_text(out_path, json.dumps({"unavailable": reason, "model": MEMBER, "wheel": WHEEL},
                                    indent=2) + "\n")


def run(args) -> int:
    setup_logging()
    if model_is_valid(args.out):
        log.info("%s: model present and checked", args.out)
        return 0
    try:
        fetch_face_model(args.out, wheel=args.wheel)
    except (RuntimeError, OSError, subprocess.SubprocessError) as e:
        if args.strict:
            log.error("face model unavailable: %s", e)
            return 1
        log.warning("face model unavailable, lipwidth will use the colour fallback: %s", e)
        write_unavailable(args.out, str(e))
        return 0
    log.info("wrote %s (sha256 %s)", args.out, SHA256)
    return 0
