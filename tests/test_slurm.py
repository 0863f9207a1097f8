"""The SLURM profile and the single-node cluster test (docs/CLUSTER.md).

The cluster run needs root, Debian's slurm-wlm and munge, and MASSY_SLURM_TEST=1 (it starts
daemons and takes minutes); without them it is skipped. The profile checks always run.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / "profiles" / "slurm" / "config.yaml"
CLUSTER = ROOT / "scripts" / "slurm_cluster.sh"
RUN = ROOT / "scripts" / "run_on_slurm.sh"


def _rule_names() -> set:
    names = set()
    for smk in (ROOT / "rules").glob("*.smk"):
        names |= set(re.findall(r"^\s*rule (\w+):", smk.read_text(encoding="utf-8"), re.M))
    return names


def test_profile_options():
    prof = yaml.safe_load(PROFILE.read_text(encoding="utf-8"))
    assert prof["executor"] == "slurm"
    # without slurmdbd, sacct never answers: the plugin must poll squeue
    assert prof["slurm-status-command"] == "squeue"
    assert prof["slurm-no-account"] is True
    assert prof["rerun-incomplete"] and prof["keep-going"]
    assert prof["latency-wait"] >= 5 and prof["retries"] >= 1
    # MinJobAge (600 s in the test cluster) must be >= 3 x the first status-check delay
    assert 3 * prof["slurm-init-seconds-before-status-checks"] <= 600
    assert {"mem_mb", "runtime", "slurm_partition"} <= set(prof["default-resources"])


def test_profile_names_real_rules():
    prof = yaml.safe_load(PROFILE.read_text(encoding="utf-8"))
    rules = _rule_names()
    assert rules, "no rules found under rules/"
    for section in ("set-resources", "groups"):
        unknown = set(prof.get(section, {})) - rules
        assert not unknown, f"{section} names rules that do not exist: {sorted(unknown)}"
    groups = set(prof["groups"].values())
    assert set(prof["group-components"]) <= groups
    # the session reference is read from raw files, so no group of per-sweep jobs waits for it
    assert "reference_frame" not in prof["groups"]


def test_scripts_parse():
    for script in (CLUSTER, RUN):
        assert os.access(script, os.X_OK), f"{script} not executable"
        subprocess.run(["bash", "-n", str(script)], check=True)


def _cluster_skip_reason():
    if os.environ.get("MASSY_SLURM_TEST") != "1":
        return "set MASSY_SLURM_TEST=1 to run the single-node SLURM test (starts daemons, minutes)"
    if os.geteuid() != 0:
        return "the single-node SLURM test must run as root"
    missing = [b for b in ("slurmctld", "slurmd", "munged", "sbatch", "squeue")
               if shutil.which(b) is None]
    if missing:
        return f"slurm-wlm/munge not installed ({', '.join(missing)}): apt-get install slurm-wlm munge"
    import importlib.util

    if importlib.util.find_spec("snakemake_executor_plugin_slurm") is None:
        return "snakemake-executor-plugin-slurm not installed: pip install -e '.[cluster]'"
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        return "needs a git checkout to snapshot the project"
    return None


@pytest.mark.slow
@pytest.mark.skipif(_cluster_skip_reason() is not None, reason=str(_cluster_skip_reason()))
def test_workflow_on_single_node_slurm(tmp_path):
    """Local run and SLURM run of the tiny fixture from one snapshot give the same outputs."""
    t0 = time.perf_counter()
    p = subprocess.run([str(RUN), "--work", str(tmp_path / "work"), "--timeout", "1500"],
                       capture_output=True, text=True, timeout=2400)
    dt = time.perf_counter() - t0
    print(p.stdout)
    print(f"single-node SLURM test: {dt:.0f} s")
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    assert "EQUAL" in p.stdout
    # the script stopped what it started
    assert not Path("/etc/slurm/slurm.conf").exists() or \
        "massy-slurm" not in Path("/etc/slurm/slurm.conf").read_text()
