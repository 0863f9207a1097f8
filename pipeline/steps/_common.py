"""What every step shares: options from the workflow, provenance, rejection of bad sweeps."""

from __future__ import annotations

import json
import logging
import sys
import traceback
from pathlib import Path

from pipeline import __version__
from pipeline.errors import PipelineError

log = logging.getLogger("pipeline")


def setup_logging(level=logging.INFO):
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def add_options_argument(p):
    p.add_argument("--options", default="{}",
                   help="JSON object: this step's config section (the workflow passes it)")


def parse_options(args, section: str | None = None) -> dict:
    """``--options`` as a dict; with ``section``: validated against that config section of
    the schema, defaults filled in (``pipeline.config.section_options``)."""
    try:
        opts = json.loads(args.options)
    except json.JSONDecodeError as e:
        raise SystemExit(f"--options: expected a JSON object: {e}")
    if not isinstance(opts, dict):
        raise SystemExit("--options: expected a JSON object")
    if section is None:
        return opts
    from pipeline.config import section_options
    from pipeline.errors import ConfigError

    try:
        return section_options(section, opts)
    except ConfigError as e:
        raise SystemExit(str(e)) from None


def add_sweep_arguments(p):
    p.add_argument("--session", required=True, type=Path, help="the session.yaml")
    p.add_argument("--sweep", required=True, help="sweep id (the sheet's safe id)")


_CODE_VERSION = []


def code_version() -> str:
    """Package version plus a hash of the package's sources, so that edits show."""
    if not _CODE_VERSION:
        import hashlib

        root = Path(__file__).resolve().parents[1]
        h = hashlib.sha256()
        for f in sorted(root.rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
        _CODE_VERSION.append(f"{__version__}+src.{h.hexdigest()[:12]}")
    return _CODE_VERSION[0]


def step_info(stage: str, options: dict | None = None, inputs: list | None = None) -> dict:
    """Provenance recorded in every output: code version, config hash, input hashes."""
    from pipeline.atomic import sha256_file
    from pipeline.config import config_hash

    return {
        "stage": stage,
        "code_version": code_version(),
        "config_hash": config_hash(options or {}),
        "inputs": {str(p): sha256_file(p) for p in (inputs or []) if Path(p).is_file()},
    }


def rejecting(stage: str, out_h5, name: str = "", speaker: str = "", info: dict | None = None):
    """Decorator-free helper: run ``fn()``; on a PipelineError write a rejection to ``out_h5``.

    Use as ``return rejecting(stage, out, ...)(lambda: work())``. Returns 0 either way: bad data
    reject the sweep, they do not fail the job. Anything else (a bug) propagates.
    """
    from pipeline.sweep import write_rejected

    def runner(fn):
        try:
            fn()
        except PipelineError as e:
            # one line: a reason is a table cell in the report and a label in QA figures
            reason = f"{stage}: " + " ".join(str(e).split())
            log.warning("sweep %s rejected: %s", name, reason)
            log.debug("%s", traceback.format_exc())
            write_rejected(out_h5, stage, reason, name=name, speaker=speaker, info=info)
        return 0

    return runner


def upstream_rejected(status: dict, stage: str, out_h5, info: dict | None = None) -> int:
    """Pass an upstream rejection on, so that every per-sweep output exists."""
    from pipeline.sweep import write_rejected

    write_rejected(out_h5, stage, status["reason"], name=status.get("name", ""),
                   speaker=status.get("speaker", ""), info=info)
    return 0
