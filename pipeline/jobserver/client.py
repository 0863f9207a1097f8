"""The fork server's client, kept to C modules: every workflow job starts a Python that runs
only this (``socket`` and ``json`` would add ~15 ms of imports per job; see server.py).

Wire format, client -> server: a 4-byte big-endian length, then NUL-separated fields (bytes
as the OS gives them): the working directory, the number of arguments, the arguments, then
``KEY=VALUE`` environment entries. The client's stdin, stdout and stderr travel as file
descriptors with the length. Server -> client: the step's exit code as 4 bytes.
"""

import _socket
import os
import struct
import sys

HDR = struct.Struct("!I")
#: The server's interpreter identity (:func:`interpreter_id`), beside its socket path.
ID_ENV = "MASSY_PIPELINE_SERVER_ID"


def interpreter_id() -> str:
    """What must be the same for a job to run in the server's forked child instead of in its
    own Python: the interpreter (path, prefix and the file itself, which differ in a conda
    environment or a container; links to it resolved) and the control group (a cluster's or Snakemake's resource
    limits and accounting apply to a cgroup, and a forked child stays in the server's)."""
    # resolved: a job's `python` and the server's `python3` are links to one interpreter
    exe = os.path.realpath(sys.executable or "")
    try:
        st = os.stat(exe)
        ino = f"{st.st_dev}:{st.st_ino}"
    except OSError:
        ino = "?"
    try:
        with open("/proc/self/cgroup", "rb") as fh:
            cgroup = fh.read().decode("utf-8", "replace").strip()
    except OSError:
        cgroup = ""
    return "\x1f".join((exe, sys.prefix, ino, cgroup))


def server_for_me(env) -> "str | None":
    """The server socket a job of this interpreter may use: the one in ``env`` when the
    server's interpreter identity there is this one's, else None (run the step here)."""
    path = env.get("MASSY_PIPELINE_SERVER")  # pipeline.jobserver.server.ENV
    if not path or env.get(ID_ENV) != interpreter_id():
        return None
    return path


def encode_request(argv, cwd: str, env) -> bytes:
    fields = [os.fsencode(cwd), str(len(argv)).encode(), *map(os.fsencode, argv),
              *(os.fsencode(k) + b"=" + os.fsencode(v) for k, v in env.items())]
    if any(b"\0" in f for f in fields):
        raise ValueError("a NUL byte in an argument or the environment")
    return b"\0".join(fields)


def decode_request(data: bytes) -> dict:
    fields = data.split(b"\0")
    n = int(fields[1])
    env = {}
    for kv in fields[2 + n:]:
        k, _, v = kv.partition(b"=")
        env[os.fsdecode(k)] = os.fsdecode(v)
    return {"cwd": os.fsdecode(fields[0]), "argv": [os.fsdecode(a) for a in fields[2:2 + n]],
            "env": env}


def recv_exact(conn, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = conn.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("connection closed")
        buf += chunk
    return buf


def run_via_server(path: str, argv: list) -> "int | None":
    """Run ``argv`` in the server at ``path``; None when no server answers (run it yourself)."""
    try:
        conn = _socket.socket(_socket.AF_UNIX, _socket.SOCK_STREAM)
    except OSError:
        return None
    try:
        try:
            conn.connect(path)
            req = encode_request(argv, os.getcwd(), os.environ)
            fds = struct.pack("3i", 0, 1, 2)
            conn.sendmsg([HDR.pack(len(req))], [(_socket.SOL_SOCKET, _socket.SCM_RIGHTS, fds)])
            conn.sendall(req)
        except (OSError, ValueError):
            return None  # nothing started yet: safe to run here instead
        try:
            (code,) = HDR.unpack(recv_exact(conn, HDR.size))
        except (OSError, ConnectionError):
            os.write(2, b"pipeline server: the job's process ended without an exit code\n")
            return 1
    finally:
        conn.close()
    return code - 256 if code > 255 else code
