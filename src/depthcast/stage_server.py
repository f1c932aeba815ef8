"""An opt-in fork server for ``python -m depthcast``: torch is imported once, not once per stage.

Every stage command imports torch, torchvision and timm, about 4.5 s on the 2-core machine; in the
``smoke`` pipeline, whose ~100 stages each run a few steps, that is a quarter of ``dvc repro``'s
time (``benchmarks/smoke_pipeline.py``). ``python -m depthcast stage-server SOCKET`` imports those
libraries once, with ``params.yaml``'s ``runtime`` pin applied first (torch reads its CPU-kernel
pin at import), and then serves. With ``DEPTHCAST_STAGE_SERVER=SOCKET`` in the environment,
``python -m depthcast ...`` is a thin client: it hands its arguments, working directory,
environment and standard streams to the server, which forks a child that runs ``cli.main`` exactly
as the command would have, and the client exits with the child's code.

What the child shares with a fresh process: the same code (no ``depthcast`` module is loaded
before the fork, so each stage reads the sources from disk), the same environment, streams and
working directory, and the same kernels and thread count (``runtime.apply`` runs in the child and
refuses a pin that differs from the one torch was imported with). The end-to-end test checks the
outcome: a baseline trained under the server and one trained by a plain ``dvc repro`` in a fresh
copy are byte-identical. A client killed by a signal closes its socket, and the server then kills
its child, so ``kill -9`` of a ``dvc repro`` stops the stage as it would without the server.

Only the client's path runs in every command, so this module imports the standard library only
at the top. The server is POSIX-only (``fork``, passing descriptors over a Unix socket); without
the variable, or when the server cannot be reached, the command runs in its own process.
"""

from __future__ import annotations

import atexit
import json
import os
import select
import signal
import socket
import struct
import sys
from pathlib import Path

ENV = "DEPTHCAST_STAGE_SERVER"
# imported once by the server: what every depth stage imports (torch's own import is ~2 s of it)
PRELOAD = ("torch", "torchvision", "timm", "numpy", "scipy", "pandas", "cv2")
_CODE = struct.Struct("!i")   # the reply: the command's exit code
_REFUSED = -1   # the server cannot run this request as a fresh process would: the client runs it


def _send(conn: socket.socket, data: bytes, fds: list[int]) -> None:
    """A length-prefixed message; ``fds`` ride along with its header (SCM_RIGHTS)."""
    socket.send_fds(conn, [struct.pack("!I", len(data))], fds)
    conn.sendall(data)


def _recv_exact(conn: socket.socket, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        chunk = conn.recv(n - len(buf))
        if not chunk:
            raise ConnectionError("the peer closed the connection")
        buf += chunk
    return buf


def run_through_server(argv: list[str]) -> int | None:
    """The client: run ``argv`` in the server named by ``$DEPTHCAST_STAGE_SERVER``; its exit code,
    or None when no server is set or reachable (the caller then runs the command itself)."""
    path = os.environ.get(ENV)
    if not path or not hasattr(socket, "send_fds"):
        return None
    conn = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    try:
        conn.connect(path)
    except OSError:
        conn.close()
        return None
    with conn:
        request = json.dumps({"argv": argv, "cwd": os.getcwd(), "env": dict(os.environ)}).encode()
        for stream in (sys.stdout, sys.stderr):
            stream.flush()
        _send(conn, request, [0, 1, 2])
        reply = _recv_exact(conn, _CODE.size)
    code = _CODE.unpack(reply)[0]
    return None if code == _REFUSED else code


def _child(request: dict, fds: list[int], listener: socket.socket) -> None:
    """In the forked child: become the command's process, run it, exit with its code."""
    listener.close()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGCHLD):
        signal.signal(sig, signal.SIG_DFL)
    os.setsid()   # its own group, so that the server can kill it and what it starts as one
    for target, fd in enumerate(fds):
        os.dup2(fd, target)
        os.close(fd)
    os.chdir(request["cwd"])
    os.environ.clear()
    os.environ.update(request["env"])
    os.environ.pop(ENV, None)   # what the stage starts runs in processes of its own
    sys.argv = ["python -m depthcast", *request["argv"]]
    code = 1
    try:
        from depthcast.cli import main

        code = main(request["argv"]) or 0
    except SystemExit as exit_:
        code = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    except BaseException:
        import traceback

        traceback.print_exc()
    finally:
        atexit._run_exitfuncs()   # what a process's own exit would run; not the server's exit
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
    os._exit(code)


def _serve_one(conn: socket.socket, listener: socket.socket, pythonpath: str | None) -> None:
    """One request: fork its child, wait for it (or for its client to die), reply its exit code."""
    header, fds, _, _ = socket.recv_fds(conn, 4, 3)
    if len(header) < 4:
        raise ConnectionError("a short request")
    (size,) = struct.unpack("!I", header)
    request = json.loads(_recv_exact(conn, size))
    if len(fds) != 3 or request["env"].get("PYTHONPATH") != pythonpath:
        for fd in fds:   # another source tree than the one the server imports from: not ours to run
            os.close(fd)
        conn.sendall(_CODE.pack(_REFUSED))
        return
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    pid = os.fork()
    if pid == 0:
        _child(request, fds, listener)
    for fd in fds:
        os.close(fd)
    pidfd = os.pidfd_open(pid)
    try:
        while True:
            ready, _, _ = select.select([pidfd, conn], [], [])
            if pidfd in ready:
                break
            if conn.recv(1, socket.MSG_PEEK) == b"":   # the client died (kill -9 of dvc repro)
                try:
                    os.killpg(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                break
    finally:
        os.close(pidfd)
    _, status = os.waitpid(pid, 0)
    code = os.waitstatus_to_exitcode(status)
    try:
        conn.sendall(_CODE.pack(code if code >= 0 else 128 - code))
    except OSError:
        pass


def serve(path: Path) -> None:
    """Import :data:`PRELOAD`, then run each request on ``path`` in a forked child.

    ``cli.main`` has applied ``params.yaml``'s runtime to this process first (``RUNTIME_COMMANDS``),
    so torch was imported under its CPU-kernel pin; each child applies it again, as a fresh process."""
    for name in PRELOAD:
        __import__(name)
    path.unlink(missing_ok=True)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(path))
    listener.listen(8)
    print(f"depthcast stage server: {path}", file=sys.stderr, flush=True)
    pythonpath = os.environ.get("PYTHONPATH")
    try:
        while True:
            conn, _ = listener.accept()
            with conn:
                try:
                    _serve_one(conn, listener, pythonpath)
                except (ConnectionError, OSError, ValueError) as err:
                    print(f"depthcast stage server: a request failed ({err})", file=sys.stderr, flush=True)
    finally:
        listener.close()
        path.unlink(missing_ok=True)
