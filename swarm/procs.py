"""The Zenoh fleet's OS processes: how many robots each hosts, spawning them with the flags
of their `ProcessConfig`, sampling their memory and CPU, and stopping them in order. Never
touches a process it did not start."""
from __future__ import annotations

import asyncio
import logging
import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from .forkclient import ForkServer, Forked
from .options import ZenohMode, ZenohOptions
from .process import ProcessConfig, process_argv

log = logging.getLogger(__name__)

PROCESSES_PER_CORE = 4
PEERS_PER_CORE = 16  # beyond this many processes per core, robots are Zenoh clients
# the most each step of `Processes.stop` waits once hurried: none for an orderly exit, a
# second after SIGTERM, then SIGKILL
HURRIED = {None: 0.0, signal.SIGTERM: 1.0, signal.SIGKILL: 5.0}


def usable_cores() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):  # not on Linux
        return max(1, os.cpu_count() or 1)


def auto_agents_per_process(robots: int, cores: int | None = None) -> int:
    """One robot per process while there are at most `PROCESSES_PER_CORE` robots per core,
    else as many per process as keeps the processes at about that many per core.

    Why: every robot process pays its memory and a Zenoh session, and decodes every message
    once, whatever number of robots it hosts; beyond a few processes per core the machine
    spends its CPU decoding the same states over and over, start-up slows, and a saturated
    machine misses Zenoh leases (a peer mesh of N processes has N(N-1)/2 links).
    `bench/zenoh_swarm.py` measures it."""
    cores = usable_cores() if cores is None else max(1, cores)
    limit = PROCESSES_PER_CORE * cores
    return 1 if robots <= limit else -(-robots // limit)


def zenoh_mode(mode: ZenohMode, processes: int, cores: int | None = None) -> ZenohMode:
    """`auto`: a peer mesh (it survives a router restart) while there are at most
    `PEERS_PER_CORE` processes per core, clients through the router beyond: a mesh's links
    grow with the square of its processes, and a large one on a saturated machine does not
    reach consensus where as many clients do (`bench/zenoh_swarm.py`)."""
    if mode != ZenohMode.AUTO:
        return ZenohMode(mode)
    cores = usable_cores() if cores is None else max(1, cores)
    return ZenohMode.PEER if processes <= PEERS_PER_CORE * cores else ZenohMode.CLIENT


@dataclass
class Proc:
    """A spawned process: robots (`ids`, `inc`) or the planner (`ids` empty)."""

    ids: tuple[int, ...]
    inc: int
    popen: subprocess.Popen | Forked
    log: IO
    killed: bool = False
    peak_rss_kb: int = 0
    # what the process costs the machine: its private pages plus its share of those it
    # shares (a forked robot shares the fork server's imports with its siblings, and its
    # RSS counts them whole)
    peak_pss_kb: int = 0
    cpu_s: float = 0.0  # user + system CPU seconds, as last sampled

    @property
    def running(self) -> bool:
        return self.popen.poll() is None


def _rss_kb(pid: int, field_name: str = "VmHWM") -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field_name + ":"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _pss_kb(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1])
    except (OSError, ValueError, IndexError):
        pass
    return 0


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return 0.0


@dataclass
class Processes:
    """Spawns and stops the swarm's processes; never touches a process it did not start."""

    config: ProcessConfig
    zopts: ZenohOptions
    run_dir: Path
    faults_path: Path
    procs: list[Proc] = field(default_factory=list)
    server: ForkServer | None = None  # forks the robot processes (`ZenohOptions.fork_server`)
    _server_log: IO | None = None

    def spawn(self, role: str, ids: tuple[int, ...] = (), inc: int = 0,
              positions: dict[int, tuple[int, int]] | None = None) -> Proc:
        name = "planner" if role == "planner" else \
            f"robots-{'-'.join(map(str, ids))}-inc{inc}"
        argv = [self.zopts.python, "-m", "gcbha.swarm.cli", role,
                *process_argv(self.config, str(self.faults_path))]
        if role == "agent":
            argv += ["--ids", ",".join(map(str, ids)), "--inc", str(inc)]
            for rid, (x, y) in sorted((positions or {}).items()):
                argv += ["--pos", f"{rid}:{x},{y}"]
        env = {**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "error")}
        key = self.config.options.swarm_key
        if key:  # by environment, not argv: argv is visible to every user of the machine
            env["GCBHA_SWARM_KEY"] = key
        logf = open(self.run_dir / f"{name}.log", "w")  # noqa: SIM115 - closed in close()
        if role == "agent" and self.zopts.fork_server:
            popen = self._forked(argv[3:], env, logf)
        else:
            popen = subprocess.Popen(argv, stdin=subprocess.PIPE, stdout=logf, stderr=logf,
                                     env=env, start_new_session=True)
        proc = Proc(ids, inc, popen, logf)
        self.procs.append(proc)
        return proc

    def _forked(self, argv: list[str], env: dict[str, str], logf: IO) -> Forked:
        """A robot process forked by the fork server (started on first use)."""
        if self.server is None:
            self._server_log = open(self.run_dir / "forkserver.log", "w")  # noqa: SIM115
            self.server = ForkServer(self.zopts.python, env, self._server_log,
                                     str(self.run_dir))
        r, w = os.pipe()
        try:
            child = self.server.spawn(argv, env, r, logf)
        except BaseException:
            os.close(w)
            raise
        finally:
            os.close(r)
        child.stdin = os.fdopen(w, "wb")
        return child

    def host(self, rid: int) -> Proc | None:
        """The running process of robot `rid`'s latest incarnation."""
        for p in reversed(self.procs):
            if rid in p.ids:
                return p if p.running and not p.killed else None
        return None

    def kill(self, proc: Proc) -> None:
        proc.peak_rss_kb = max(proc.peak_rss_kb, _rss_kb(proc.popen.pid))
        proc.cpu_s = max(proc.cpu_s, _cpu_s(proc.popen.pid))
        proc.killed = True
        proc.popen.send_signal(signal.SIGKILL)

    def sample_rss(self) -> None:
        """Peak memory and CPU time of the running processes, so far."""
        for p in self.procs:
            if p.running:
                p.peak_rss_kb = max(p.peak_rss_kb, _rss_kb(p.popen.pid))
                p.peak_pss_kb = max(p.peak_pss_kb, _pss_kb(p.popen.pid))
                p.cpu_s = max(p.cpu_s, _cpu_s(p.popen.pid))

    def failed_early(self) -> list[Proc]:
        return [p for p in self.procs if not p.running and not p.killed]

    def log_tail(self, proc: Proc, lines: int = 5) -> str:
        proc.log.flush()
        path = Path(proc.log.name)
        text = path.read_text(errors="replace").strip().splitlines() if path.exists() else []
        return " | ".join(text[-lines:])

    async def stop(self, timeout: float, hurry: asyncio.Event | None = None) -> None:
        """Wait for the processes to exit after `stop`; then SIGTERM, then SIGKILL. Once
        `hurry` is set, the waits shrink to `HURRIED` (a second signal to the launcher)."""
        for p in self.procs:
            if p.running and p.popen.stdin:
                try:
                    p.popen.stdin.close()  # end of stdin: stop (if `stop` was not heard)
                except OSError:
                    pass
        for sig, wait in ((None, timeout), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            alive = [p for p in self.procs if p.running]
            if not alive:
                break
            if sig is not None:
                for p in alive:
                    p.popen.send_signal(sig)
            began = time.monotonic()
            deadline = began + wait
            while any(p.running for p in alive) and time.monotonic() < deadline:
                if hurry is not None and hurry.is_set():
                    deadline = min(deadline, began + HURRIED[sig])
                await asyncio.sleep(0.05)

    def close(self) -> None:
        for p in self.procs:
            if p.running:  # pragma: no cover - stop() ran first
                p.popen.kill()
            try:
                p.popen.wait(5)
            except subprocess.TimeoutExpired:  # pragma: no cover
                log.error("process %s did not exit", p.popen.pid)
            if p.popen.stdin:
                try:
                    p.popen.stdin.close()
                except OSError:
                    pass
            p.log.close()
        if self.server is not None:
            self.server.close()
            self._server_log.close()
