"""A fork server for the robot processes of a Zenoh fleet.

A robot process started from scratch pays the interpreter, the imports of numpy, numba,
Zenoh and the robot's own modules, and the loading of the auction's compiled kernels; a
fleet of them on a few cores takes long to join. The server (`python -m gcbha.swarm.forkserver FD RUN_DIR`) imports all that once, opens no Zenoh
session and starts no thread, and forks one child per request; each child is then an
ordinary `gcbha agent` process (its own session, process group, stdin and log), at the
cost of a fork. Children share the server's pages until they write them; `ps` shows them
with the server's command line (the run folder names the run; a robot's log names it).

The launcher's side is `ForkServer` (swarm/forkclient.py). The server is a child of the
launcher, the robots its children: it reaps them and reports each exit status on the
socket; it exits once its stdin is closed and its last child has exited, so it never
outlives the launcher by more than its children do (and they stop at the end of their own
stdin).

Requests and notices are datagrams on a SOCK_SEQPACKET socket pair: a request is JSON
`{"argv": [...], "env": {...}}` with two descriptors (the child's stdin, and its log for
stdout and stderr); the answer `{"pid": P}` or `{"error": "..."}`; an exit notice
`{"exit": P, "code": C}` (C negative: killed by signal -C, as `Popen.returncode`).
"""
from __future__ import annotations

import gc
import json
import os
import select
import signal
import socket
import sys

from .forkclient import MAX_DATAGRAM

# what a robot process imports (`gcbha agent`), loaded once by the server
PRELOAD = ("gcbha.swarm.cli", "gcbha.swarm.process", "gcbha.swarm.robots",
           "gcbha.transport.zenoh")


def serve(sock: socket.socket) -> int:
    """Fork a child per request until stdin is closed and no child is left."""
    import importlib

    for name in PRELOAD:
        importlib.import_module(name)
    from gcbha.agents.kernels import warm_up

    warm_up()  # the auction's compiled kernels, inherited by every robot
    # what the imports made is never collected: no child's collector touches (and copies)
    # the pages they share with the server
    gc.freeze()
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda *_: None)  # (the wakeup fd does the work)
    children: set[int] = set()
    stdin_open = True
    while stdin_open or children:
        watch = [sock, wake_r] + ([sys.stdin.fileno()] if stdin_open else [])
        ready, _, _ = select.select(watch, [], [], 1.0)
        if sys.stdin.fileno() in ready and stdin_open and not os.read(sys.stdin.fileno(), 4096):
            stdin_open = False
        if wake_r in ready:
            os.read(wake_r, 4096)
        _reap(sock, children)
        if sock in ready:
            try:
                data, fds, _, _ = socket.recv_fds(sock, MAX_DATAGRAM, 2)
            except OSError:
                data, fds = b"", []
            if not data:  # the launcher is gone
                stdin_open = False
                continue
            pid = _fork(data, fds, sock, wake_r, wake_w)
            for fd in fds:
                os.close(fd)
            if pid is not None:
                children.add(pid)
                _send(sock, {"pid": pid})
    return 0


def _reap(sock: socket.socket, children: set[int]) -> None:
    for pid in list(children):
        try:
            done, status = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            done, status = pid, 0
        if done:
            children.discard(pid)
            _send(sock, {"exit": pid, "code": os.waitstatus_to_exitcode(status)})


def _send(sock: socket.socket, msg: dict) -> None:
    try:
        sock.send(json.dumps(msg).encode())
    except OSError:
        pass  # the launcher is gone: nobody to tell


def _fork(data: bytes, fds: list[int], sock: socket.socket, *own: int) -> int | None:
    try:
        request = json.loads(data)
        argv, env = list(request["argv"]), dict(request["env"])
        stdin_fd, log_fd = fds
    except (ValueError, KeyError, TypeError) as exc:
        _send(sock, {"error": f"bad request: {exc}"})
        return None
    pid = os.fork()
    if pid:
        return pid
    code = 1
    try:  # the child: an ordinary `gcbha agent` process from here on
        os.setsid()
        signal.set_wakeup_fd(-1)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        os.dup2(stdin_fd, 0)
        os.dup2(log_fd, 1)
        os.dup2(log_fd, 2)
        for fd in (stdin_fd, log_fd, sock.fileno(), *own):
            os.close(fd)
        os.environ.clear()
        os.environ.update(env)
        sys.argv = ["gcbha", *argv]
        from gcbha.swarm.cli import main

        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # noqa: BLE001 - said on its log, and the exit status says so
        import traceback

        traceback.print_exc()
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # noqa: BLE001
                pass
        os._exit(code)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) not in (1, 2) or not args[0].isdigit():
        print("usage: python -m gcbha.swarm.forkserver FD [LABEL] (started by the launcher; "
              "the label, the run folder, only names the processes in `ps`)", file=sys.stderr)
        return 2
    return serve(socket.socket(fileno=int(args[0])))


if __name__ == "__main__":
    sys.exit(main())
