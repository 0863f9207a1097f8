"""Bounded, seeded fuzz run of the binary readers (docs/HARDENING.md).

    python tests/helpers/fuzz_readers.py [--n 10000] [--seed 1] [--readers ag100,est,pos,ssff]

Per reader: ``n`` inputs, half random bytes (with the format's magic or header start half of
the time) and half mutations of valid files (cuts, flips, inserted bytes and tokens, edited
header numbers). Each input runs in a worker process under ``RLIMIT_AS`` (memory) and a
per-input wall-clock limit; the worker is restarted after a hang or a crash. Outcomes:
``ok`` (a valid sweep), ``error`` (the project's own ``PipelineError``), and the failures
``crash`` (any other exception), ``memory`` (MemoryError or the worker killed by the limit),
``hang`` (over the time limit). Prints inputs/s per reader against a baseline measured in the
same run (the reader on its unmutated seed file, in the same worker), the outcome counts and
the first failing inputs (saved under ``--save`` for replay). Exit status 1 on any failure.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import random
import re
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

READERS = ("ag100", "est", "pos", "ssff")
MEMORY_LIMIT_BYTES = 3 << 30
TIME_LIMIT_S = 5.0
TOKENS = [b"nan", b"inf", b"-1", b"0", b"\n", b"\t", b" ", b"99999999999", b"1e308", b"-1e308",
          b"\x00" * 4, b"\xff" * 4, b"\x7f\xff\xff\xff", b"EST_Header_End\n",
          b"-----------------\n", b"Column x_posx DOUBLE 1\n", b"Column y FLOAT 999999999\n",
          b"NumFrames 2147483647\n", b"NumChannels 100000\n", b"DataType binary\n",
          b"Record_Freq 0\n", b"Record_Freq -1\n", b"Machine SPARC\n", b"=", b"AG50xDATA_V003"]
NUMBER = re.compile(rb"\d+(\.\d+)?")


# ---------------------------------------------------------------------------------------------
# seed files and reader calls


def make_seeds(folder: Path, rng) -> dict:
    """Valid files of every reader in ``folder``: ``{reader: {role: bytes}}``."""
    import numpy as np

    from pipeline.io.ag100 import write_ag100_protocol, write_ag100_sweep
    from pipeline.io.est import write_est_track
    from pipeline.io.pos import write_pos
    from pipeline.io.ssff import write_ssff

    nrng = np.random.default_rng(rng.randrange(1 << 30))
    write_ag100_sweep(folder, "ST", 1, nrng.uniform(-50, 50, (40, 10, 2)))
    write_ag100_protocol(folder, "ST", [{"number": 1, "n_samples": 40, "start_s": 0,
                                         "comment": "c"}])
    names = ["ui_x", "ui_y", "bn_x", "bn_y", "tt_x", "tt_y"]
    t = np.arange(30) / 500
    write_est_track(folder / "a.ema", t, nrng.normal(size=(30, 6)), names)
    write_est_track(folder / "b.ema", t, nrng.normal(size=(30, 6)), names, data_type="binary")
    write_pos(folder / "a.pos", nrng.normal(size=(30, 4, 7)), header_bytes=512)
    write_ssff(folder / "u.jw", {f"jw_pos{a}": nrng.normal(size=30) for a in "xyz"}, 200.0)
    return {
        "ag100": {"ST.001": (folder / "ST.001").read_bytes(),
                  "ST.101": (folder / "ST.101").read_bytes(),
                  "ST.PRT": (folder / "ST.PRT").read_bytes()},
        "est": {"a.ema": (folder / "a.ema").read_bytes(), "b.ema": (folder / "b.ema").read_bytes()},
        "pos": {"a.pos": (folder / "a.pos").read_bytes()},
        "ssff": {"u.jw": (folder / "u.jw").read_bytes()},
    }


def read_input(reader: str, folder: Path, name: str):
    """Call ``reader`` on the file ``name`` in ``folder`` (its family beside it)."""
    if reader == "ag100":
        from pipeline.io.ag100 import read_ag100_sweep

        files = {"coords_1_5": folder / "ST.001", "coords_6_10": folder / "ST.101",
                 "tilt_1_5": folder / "ST.T01", "tilt_6_10": folder / "ST.U01",
                 "protocol": folder / "ST.PRT"}
        return read_ag100_sweep(files, {"1": "nose", "2": "upper_incisor", "7": "jaw"}, {})
    if reader == "est":
        from pipeline.io.est import read_est_sweep

        return read_est_sweep(folder / name)
    if reader == "pos":
        from pipeline.io.pos import read_pos_sweep

        return read_pos_sweep(folder / name)
    if reader == "ssff":
        from pipeline.io.ssff import read_ssff_sweep

        return read_ssff_sweep(folder / "u")
    if reader == "selftest-hang":  # the harness's own check: these must be caught
        time.sleep(3600)
    if reader == "selftest-memory":
        return bytearray(64 << 30)
    raise ValueError(reader)


# ---------------------------------------------------------------------------------------------
# inputs


def mutate(data: bytes, rng: random.Random) -> bytes:
    b = bytearray(data)
    for _ in range(rng.randint(1, 4)):
        op = rng.choice(["cut", "flip", "insert", "token", "zero", "number", "dup"])
        i = rng.randint(0, len(b))
        if op == "cut":
            del b[i:]
        elif op == "flip" and i < len(b):
            b[i] ^= 1 << rng.randrange(8)
        elif op == "insert":
            b[i:i] = rng.randbytes(rng.randint(1, 16))
        elif op == "token":
            b[i:i] = rng.choice(TOKENS)
        elif op == "zero":
            b[i:i + 4] = bytes(len(b[i:i + 4]))
        elif op == "dup":
            j = rng.randint(i, min(len(b), i + 64))
            b[i:i] = b[i:j]
        elif op == "number":  # a header count or rate made absurd
            nums = list(NUMBER.finditer(bytes(b[:4096])))
            if nums:
                m = rng.choice(nums)
                b[m.start():m.end()] = rng.choice([b"0", b"-1", b"4294967297", b"1e9",
                                                   b"99999999999999999999", b"nan"])
    return bytes(b)


def make_input(reader: str, seeds: dict, rng: random.Random) -> tuple[str, bytes]:
    """(file name, bytes) of one input: random bytes or a mutated seed."""
    name, data = rng.choice(sorted(seeds[reader].items()))
    if reader == "ag100" and name == "ST.101" and rng.random() < 0.7:
        name, data = "ST.001", seeds[reader]["ST.001"]
    if rng.random() < 0.5:
        head = data[:rng.choice([0, 8, 32, 200])] if rng.random() < 0.5 else b""
        return name, head + rng.randbytes(rng.choice([0, 1, 7, 20, 64, 400, 4000]))
    return name, mutate(data, rng)


# ---------------------------------------------------------------------------------------------
# the worker


def _worker(conn, folder: str, memory_limit: int):
    import resource

    from pipeline.errors import PipelineError

    if memory_limit:
        resource.setrlimit(resource.RLIMIT_AS, (memory_limit, memory_limit))
    folder = Path(folder)
    dirty = None  # the file the previous input replaced
    while True:
        msg = conn.recv()
        if msg is None:
            return
        reader, name, data, family = msg
        for n, b in family.items():  # restore the family, then write the input
            if dirty is None or n == dirty or not (folder / n).exists():
                (folder / n).write_bytes(b)
        (folder / name).write_bytes(data)
        dirty = name
        try:
            sw = read_input(reader, folder, name)
            import numpy as np

            assert sw.pos_mm.ndim == 3 and sw.pos_mm.shape[2] == 2
            assert len(sw.roles) == sw.pos_mm.shape[1]
            assert np.isfinite(sw.fs_hz) and sw.fs_hz > 0
            conn.send(("ok", ""))
        except PipelineError as e:
            conn.send(("error", type(e).__name__))
        except MemoryError:
            conn.send(("memory", traceback.format_exc(limit=-3)))
        except BaseException as e:  # noqa: BLE001 - everything else is a finding
            conn.send(("crash", f"{type(e).__name__}: {e}\n{traceback.format_exc(limit=-3)}"))


class Runner:
    """A worker process with a memory limit; restarted after a hang or a death."""

    def __init__(self, folder: Path, memory_limit=MEMORY_LIMIT_BYTES, time_limit=TIME_LIMIT_S):
        self.folder, self.memory_limit, self.time_limit = folder, memory_limit, time_limit
        self.ctx = mp.get_context("fork")
        self.proc = None
        self._start()

    def _start(self):
        self.conn, child = self.ctx.Pipe()
        self.proc = self.ctx.Process(target=_worker, args=(child, str(self.folder),
                                                           self.memory_limit), daemon=True)
        self.proc.start()
        child.close()

    def run(self, reader, name, data, family) -> tuple[str, str]:
        self.conn.send((reader, name, data, family))
        if not self.conn.poll(self.time_limit):
            self.proc.kill()
            self.proc.join()
            self._start()
            return "hang", f"over {self.time_limit} s"
        try:
            return self.conn.recv()
        except EOFError:  # the worker died (the memory limit can kill it in C code)
            self.proc.join()
            code = self.proc.exitcode
            self._start()
            return "memory" if code in (-9, -6) else "crash", f"worker died ({code})"

    def close(self):
        try:
            self.conn.send(None)
            self.proc.join(2)
        finally:
            if self.proc.is_alive():
                self.proc.kill()


def fuzz(readers=READERS, n: int = 10000, seed: int = 1, save: Path | None = None,
         memory_limit=MEMORY_LIMIT_BYTES, time_limit=TIME_LIMIT_S) -> dict:
    """Run ``n`` inputs per reader; ``{reader: {"counts", "failures", "seconds",
    "baseline_s"}}`` (failures: up to 20 ``(outcome, detail, name, data)``)."""
    results = {}
    with tempfile.TemporaryDirectory(prefix="massy-fuzz-") as tmp:
        tmp = Path(tmp)
        rng = random.Random(seed)
        seeds = make_seeds(tmp, rng)
        runner = Runner(tmp, memory_limit, time_limit)
        try:
            for reader in readers:
                family = seeds[reader]
                # baseline: the same worker round trip on the unmutated seed
                name0, data0 = sorted(family.items())[0]
                t0 = time.perf_counter()
                nb = max(20, n // 50)
                for _ in range(nb):
                    out = runner.run(reader, name0, data0, family)
                    assert out[0] == "ok", (reader, out)
                base = (time.perf_counter() - t0) / nb
                counts = {k: 0 for k in ("ok", "error", "crash", "memory", "hang")}
                failures = []
                t0 = time.perf_counter()
                for _ in range(n):
                    name, data = make_input(reader, seeds, rng)
                    outcome, detail = runner.run(reader, name, data, family)
                    counts[outcome] += 1
                    if outcome not in ("ok", "error") and len(failures) < 20:
                        failures.append((outcome, detail, name, data))
                        if save is not None:
                            save.mkdir(parents=True, exist_ok=True)
                            (save / f"{reader}-{len(failures)}-{name}").write_bytes(data)
                results[reader] = {"counts": counts, "failures": failures,
                                   "seconds": time.perf_counter() - t0, "baseline_s": base}
        finally:
            runner.close()
    return results


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=10000, help="inputs per reader")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--readers", default=",".join(READERS))
    ap.add_argument("--save", type=Path, help="save failing inputs here")
    ap.add_argument("--time-limit", type=float, default=TIME_LIMIT_S, help="s per input")
    ap.add_argument("--memory-gb", type=float, default=MEMORY_LIMIT_BYTES / 2**30)
    args = ap.parse_args(argv)
    res = fuzz(args.readers.split(","), args.n, args.seed, args.save,
               int(args.memory_gb * 2**30), args.time_limit)
    bad = 0
    print(f"{'reader':8} {'inputs/s':>9} {'baseline/s':>10} {'ratio':>6}  outcomes")
    for reader, r in res.items():
        rate = args.n / r["seconds"]
        brate = 1.0 / r["baseline_s"]
        c = r["counts"]
        print(f"{reader:8} {rate:9.0f} {brate:10.0f} {rate / brate:6.2f}  "
              + " ".join(f"{k}={v}" for k, v in c.items()))
        for outcome, detail, name, data in r["failures"][:5]:
            print(f"  {outcome} on {name} ({len(data)} bytes): {detail.strip()[:400]}")
        bad += c["crash"] + c["memory"] + c["hang"]
    print("no crash, hang or memory blow-up" if bad == 0 else f"{bad} failing inputs")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
