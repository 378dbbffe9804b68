"""The launcher's side of the fork server (swarm/forkserver.py): `ForkServer` starts the
server process and asks it for robot processes; `spawn(argv, env, stdin, log)` returns a
`Forked`, which behaves as the `subprocess.Popen` the rest of `procs.py` uses (pid, poll,
returncode, send_signal, kill, wait, stdin).

Requests and notices are datagrams on a SOCK_SEQPACKET socket pair: a request is JSON
`{"argv": [...], "env": {...}}` with two descriptors (the child's stdin, and its log for
stdout and stderr); the answer `{"pid": P}` or `{"error": "..."}`; an exit notice
`{"exit": P, "code": C}` (C negative: killed by signal -C, as `Popen.returncode`).
"""
from __future__ import annotations

import json
import os
import select
import signal
import socket
import subprocess
import time
from collections.abc import Mapping, Sequence
from typing import IO

MAX_DATAGRAM = 1 << 20
ANSWER_TIMEOUT_S = 30.0


class ForkServerError(RuntimeError):
    """The fork server did not start, or did not answer a request."""


class ForkServer:
    """The launcher's handle on one fork server process."""

    def __init__(self, python: str, env: Mapping[str, str], log: IO, label: str = "") -> None:
        ours, theirs = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        # (no BLAS thread pool in the server: a fork keeps only the forking thread)
        env = {**env, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
        self.popen = subprocess.Popen(
            [python, "-m", "gcbha.swarm.forkserver", str(theirs.fileno()),
             *([label] if label else [])],
            stdin=subprocess.PIPE, stdout=log, stderr=log, env=env, pass_fds=[theirs.fileno()],
            start_new_session=True)
        theirs.close()
        self.sock = ours
        self.codes: dict[int, int] = {}  # child pid -> exit code, as reported

    def spawn(self, argv: Sequence[str], env: Mapping[str, str], stdin_fd: int,
              log: IO) -> Forked:
        """A child running `python -m gcbha.swarm.cli` with `argv` (after the module)."""
        request = json.dumps({"argv": list(argv), "env": dict(env)}).encode()
        try:
            socket.send_fds(self.sock, [request], [stdin_fd, log.fileno()])
        except OSError as exc:
            raise ForkServerError(f"fork server gone: {exc}") from None
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        while True:  # exit notices of earlier children may come first
            answer = self._receive(max(0.0, deadline - time.monotonic()))
            if answer is None:
                raise ForkServerError(f"fork server did not answer within "
                                      f"{ANSWER_TIMEOUT_S:.0f} s (exit {self.popen.poll()})")
            if "pid" in answer:
                return Forked(self, answer["pid"])
            if "error" in answer:
                raise ForkServerError(f"fork server: {answer['error']}")

    def drain(self) -> None:
        """Take in the exit notices that arrived."""
        while self._receive(0.0) is not None:
            pass

    def _receive(self, timeout: float) -> dict | None:
        """One datagram (an exit notice is recorded), or None when none came in time."""
        ready, _, _ = select.select([self.sock], [], [], timeout)
        if not ready:
            return None
        try:
            data = self.sock.recv(MAX_DATAGRAM)
        except OSError:
            return None
        if not data:
            return None
        msg = json.loads(data)
        if "exit" in msg:
            self.codes[msg["exit"]] = msg["code"]
        return msg

    def close(self, timeout: float = 5.0) -> None:
        """Close its stdin: it exits once its children have."""
        if self.popen.stdin:
            try:
                self.popen.stdin.close()
            except OSError:
                pass
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(5)
        self.sock.close()


class Forked:
    """A child of the fork server, seen as the `subprocess.Popen` of a spawned process."""

    def __init__(self, server: ForkServer, pid: int) -> None:
        self.server, self.pid = server, pid
        self.stdin: IO | None = None  # the write end of its stdin, set by the spawner

    @property
    def returncode(self) -> int | None:
        return self.server.codes.get(self.pid)

    def poll(self) -> int | None:
        if self.returncode is None:
            self.server.drain()
        return self.returncode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() > deadline:
                raise subprocess.TimeoutExpired(f"pid {self.pid}", timeout)
            self.server._receive(0.05)
        return self.returncode
