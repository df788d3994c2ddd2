"""What a training process does around its steps to survive a cluster: preemption signals, the death of
its launcher, a hung peer, a second launch on the same run folder, bad shards. ``train.trainer`` calls
these from a few lines; ``train.launch`` takes the run-folder lock. docs/training.md ("What survives
what") states the guarantees and the tests that check them.

* :class:`StopRequest`: SIGTERM and SIGUSR1 (Slurm's ``--signal=USR1@120``) only set a flag; after each
  completed step every rank asks :meth:`StopRequest.stop_now`, and all ranks stop after the same step,
  agreed through the process group's key-value store (no collective and no device sync per step).
* :func:`die_with_parent`: the kernel sends SIGKILL to this process when its parent (torchrun's agent)
  dies (``prctl(PR_SET_PDEATHSIG)``), so no trainer outlives its launcher.
* :class:`Heartbeat`: each rank records its last completed step in the store; a watchdog thread that
  sees no step completed for ``hang_timeout_s`` (default: ``dist_timeout_s``) ends the process naming the rank that is behind and its
  last step, so the group fails (or torchrun restarts it) instead of hanging.
* :class:`RunLock`: ``RUN_DIR/run.lock`` names the launch that owns the folder (host, pid, start time);
  a second launch is refused while that process lives; a stale lock (its holder gone) is taken over with
  a warning.
* :class:`BadShards`: the ``bad_data: skip`` bookkeeping: the corrupt shards every rank's loader skipped,
  made the same on every rank at each log step, counted in metrics.jsonl and the final report; more than
  ``max_bad_shards`` stops the run on every rank at the same step.
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch.distributed as dist

#: Exit status of ``train.launch`` after a preemption checkpoint: EX_TEMPFAIL (sysexits.h), "try again";
#: scripts/slurm/train.sbatch requeues the job on it. The trainer processes themselves exit 0 then, so
#: torchrun does not count them as failed (and does not restart them).
EXIT_PREEMPTED = 75
#: Exit status of a trainer process whose watchdog found the group hung.
EXIT_HUNG = 70
#: Signals that ask for a checkpoint and a clean stop.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGUSR1)
#: File rank 0 writes after the preemption checkpoint (read by train.launch).
PREEMPTED_FILE = "preempted.json"
LOCK_FILE = "run.lock"

_PR_SET_PDEATHSIG = 1


def restart_count() -> int:
    """torchrun's restart count of this worker group (0 on the first start, or without torchrun)."""
    return int(os.environ.get("TORCHELASTIC_RESTART_COUNT", "0") or 0)


def restart_store(rank: int, world_size: int, timeout: Any = None) -> dict:
    """``init_process_group`` arguments for a group that torchrun restarted: its agent's store wrapped in a
    prefix of the restart count. torchrun keeps one store across restarts, so without the prefix a new rank
    can read a killed rank's gloo address (``Connection refused`` until the timeout): seen on this VM after
    a SIGKILL of rank 1. Empty (torch's own env:// rendezvous) on the first start or without the agent's
    store."""
    if restart_count() == 0 or os.environ.get("TORCHELASTIC_USE_AGENT_STORE") != "True":
        return {}
    kw = {} if timeout is None else {"timeout": timeout}
    store = dist.TCPStore(os.environ["MASTER_ADDR"], int(os.environ["MASTER_PORT"]), world_size, is_master=False, **kw)
    return {
        "store": dist.PrefixStore(f"any4d/attempt_{restart_count()}", store),
        "rank": rank,
        "world_size": world_size,
    }


def default_store():
    """The default process group's key-value store (torchrun's TCPStore), or None in one process."""
    if not (dist.is_available() and dist.is_initialized()):
        return None
    return dist.distributed_c10d._get_default_store()


# -- parent death ------------------------------------------------------------------------------------------
def die_with_parent(sig: int = signal.SIGKILL) -> bool:
    """Ask the kernel to send ``sig`` to this process when its parent dies (Linux ``PR_SET_PDEATHSIG``); if
    the parent is already gone (re-parented to init or a subreaper before the call), exit now. False where
    the call is not available (not Linux)."""
    parent = os.getppid()
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0) != 0:
            return False
    except (OSError, AttributeError):
        return False
    if parent == 1 or os.getppid() != parent:
        print(f"pid {os.getpid()}: the parent process is gone; exiting", file=sys.stderr, flush=True)
        os._exit(1)
    return True


def set_parent_death_signal(sig: int = signal.SIGTERM) -> None:
    """``preexec_fn`` for a child that must get ``sig`` when the process starting it dies."""
    try:
        ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    except (OSError, AttributeError):
        pass


# -- preemption --------------------------------------------------------------------------------------------
class StopRequest:
    """A stop asked by SIGTERM / SIGUSR1, agreed by every rank at the same step.

    The handler only records the signal (a second signal during the checkpoint write changes nothing).
    After each completed step, :meth:`stop_now` on every rank: a rank that holds a signal and finds no
    decision yet claims it (``store.add``, the first one wins) and stores ``stop_at = its step + 1``. The
    ranks run in lock-step within one step (each step has collectives), so a rank that just completed step
    k knows no other rank has completed k + 1, and every rank reads the decision before it passes that
    step. In one process there is no store: the signal stops after the current step."""

    def __init__(self, store: Any = None, world_size: int = 1, prefix: str | None = None):
        self.store, self.world_size = store, world_size
        self.prefix = prefix or f"any4d/stop/{restart_count()}"
        self.signum: int | None = None
        self.stop_at: int | None = None
        self._claimed = False
        self._previous: dict[int, Any] = {}

    def install(self) -> StopRequest:
        for s in STOP_SIGNALS:
            self._previous[s] = signal.signal(s, self._handle)
        return self

    def uninstall(self) -> None:
        for s, h in self._previous.items():
            signal.signal(s, h)
        self._previous = {}

    def _handle(self, signum: int, frame) -> None:
        if self.signum is None:
            self.signum = signum
            print(
                f"pid {os.getpid()}: {signal.Signals(signum).name}: stopping after the current step with a checkpoint",
                file=sys.stderr,
                flush=True,
            )

    @property
    def signal_name(self) -> str | None:
        return None if self.signum is None else signal.Signals(self.signum).name

    def stop_now(self, step: int) -> bool:
        """Whether every rank stops after completed step ``step`` (the same answer on every rank)."""
        if self.stop_at is None:
            if self.store is None or self.world_size == 1:
                if self.signum is not None:
                    self.stop_at = step
            else:
                if self.signum is not None and not self._claimed:
                    self._claimed = True
                    if self.store.add(f"{self.prefix}/claims", 1) == 1:
                        self.store.set(f"{self.prefix}/at", str(step + 1))
                if self.store.check([f"{self.prefix}/at"]):
                    self.stop_at = int(self.store.get(f"{self.prefix}/at"))
        return self.stop_at is not None and step >= self.stop_at


# -- hang detection ----------------------------------------------------------------------------------------
#: Seconds between a rank's liveness stamps (written by its watchdog thread, which runs while the main
#: thread waits in a collective) and the age after which a rank counts as not responding.
ALIVE_PERIOD_S = 1.0
ALIVE_STALE_S = 5.0


def describe_hang(
    me: int,
    waited_s: float,
    timeout_s: float,
    beats: dict[int, tuple[int, float] | None],
    now: float,
    alive: dict[int, float | None] | None = None,
) -> str:
    """The message of a hang: which rank is behind and its last step. ``beats``: rank -> (last completed
    step, wall time of it) or None (never reported); ``alive``: rank -> wall time of its last liveness stamp.
    Behind is, in this order: a rank whose liveness stamp is older than ``ALIVE_STALE_S`` (its process is
    stopped, dead or stuck holding the interpreter, while the others wait in a collective), a rank that never
    completed a step, the rank with the lowest last step (then the oldest)."""
    alive = alive or {}
    stale = sorted((t, r) for r, t in alive.items() if t is not None and now - t > ALIVE_STALE_S)
    silent = sorted(r for r, b in beats.items() if b is None)
    if stale:
        t, behind = stale[0]
        last = "never completed a step" if beats.get(behind) is None else f"last completed step {beats[behind][0]}"
        what = f"{last}; its process stopped responding {now - t:.0f} s ago"
    elif silent:
        behind, what = silent[0], "never completed a step"
    else:
        behind = min(beats, key=lambda r: (beats[r][0], beats[r][1]))
        step, t = beats[behind]
        what = f"last completed step {step}, {now - t:.0f} s ago"
    steps = ", ".join(f"rank {r}: {'-' if b is None else b[0]}" for r, b in sorted(beats.items()))
    return (
        f"rank {me}: no step completed for {waited_s:.0f} s (hang_timeout_s={timeout_s:g}); rank {behind} "
        f"is behind ({what}): it hangs or died. Last steps: {steps}. Ending the group."
    )


class Heartbeat:
    """Per-rank progress in the store and a watchdog thread that fails the process after ``timeout_s``
    without a completed step (armed after the first step; :meth:`pause` around long waits that are not
    steps, e.g. the final checkpoint)."""

    def __init__(
        self,
        store: Any,
        rank: int,
        world_size: int,
        timeout_s: float,
        on_hang: Callable[[str], None] | None = None,
        prefix: str | None = None,
    ):
        self.store, self.rank, self.world = store, rank, world_size
        self.timeout_s = timeout_s
        self.prefix = prefix or f"any4d/beat/{restart_count()}"
        self.on_hang = on_hang or _exit_hung
        self.last = time.monotonic()
        self.armed = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def beat(self, step: int) -> None:
        self.last = time.monotonic()
        self.armed = True
        if self.store is not None:
            self.store.set(f"{self.prefix}/{self.rank}", f"{step} {time.time():.3f}")

    def pause(self) -> None:
        self.armed = False

    def beats(self) -> dict[int, tuple[int, float] | None]:
        out: dict[int, tuple[int, float] | None] = {}
        for r in range(self.world):
            key = f"{self.prefix}/{r}"
            try:
                if self.store is not None and self.store.check([key]):
                    step, t = self.store.get(key).decode().split()
                    out[r] = (int(step), float(t))
                else:
                    out[r] = None
            except (RuntimeError, OSError, ValueError):  # the store is gone with its host: report what we know
                out[r] = None
        return out

    def alive(self) -> dict[int, float | None]:
        """rank -> wall time of its last liveness stamp (None: none yet, or the store is gone)."""
        out: dict[int, float | None] = {}
        for r in range(self.world):
            key = f"{self.prefix}/alive/{r}"
            try:
                out[r] = float(self.store.get(key)) if self.store is not None and self.store.check([key]) else None
            except (RuntimeError, OSError, ValueError):
                out[r] = None
        return out

    def stamp(self) -> None:
        """This rank's liveness stamp (from the watchdog thread, also while the main thread waits)."""
        if self.store is not None:
            try:
                self.store.set(f"{self.prefix}/alive/{self.rank}", f"{time.time():.3f}")
            except (RuntimeError, OSError):  # the store's host (torchrun's agent) is gone: nothing to tell
                pass

    def check(self) -> str | None:
        """The hang message if no step completed for ``timeout_s`` (armed), else None."""
        waited = time.monotonic() - self.last
        if not self.armed or waited <= self.timeout_s:
            return None
        return describe_hang(self.rank, waited, self.timeout_s, self.beats(), time.time(), self.alive())

    def start(self) -> Heartbeat:
        def run() -> None:
            period = max(0.05, min(1.0, self.timeout_s / 100))  # fires before the collective timeout (same value)
            next_stamp = 0.0
            while not self._stop.wait(period):
                if time.monotonic() >= next_stamp:
                    self.stamp()
                    next_stamp = time.monotonic() + ALIVE_PERIOD_S
                msg = self.check()
                if msg is not None:
                    self.on_hang(msg)
                    return

        self._thread = threading.Thread(target=run, name="any4d-heartbeat", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()


def _exit_hung(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)
    os._exit(EXIT_HUNG)


# -- run-folder lock ---------------------------------------------------------------------------------------
class RunLockError(RuntimeError):
    """The run folder is owned by a live launch."""


def _proc_start_ticks(pid: int) -> int | None:
    """The start time of ``pid`` in clock ticks since boot (``/proc/PID/stat`` field 22), None if gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return int(stat[stat.rindex(")") + 2 :].split()[19])


def _boot_id() -> str | None:
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip()
    except OSError:
        return None


@dataclass
class RunLock:
    """``RUN_DIR/run.lock``, created exclusively (``O_EXCL``) by the launch that owns the run folder.

    The file holds host, pid, the process's start tick and the boot id (so a reused pid or a reboot is not
    mistaken for the holder), the start time and the Slurm job id (a requeued job takes its own lock over).
    On the same host a holder whose process is gone is stale: :meth:`acquire` takes the lock over with a
    warning. A holder on another host cannot be checked from here: refused, naming it (remove the file by
    hand if that launch is known to be dead), unless it is the same Slurm job."""

    path: Path
    record: dict

    @staticmethod
    def _mine() -> dict:
        return {
            "host": socket.gethostname(),
            "pid": os.getpid(),
            "start_ticks": _proc_start_ticks(os.getpid()),
            "boot_id": _boot_id(),
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "slurm_job_id": os.environ.get("SLURM_JOB_ID"),
        }

    @staticmethod
    def holder_alive(rec: dict) -> bool | None:
        """True / False for a holder on this host; None when it cannot be told (another host). A holder of
        the same Slurm job (``SLURM_JOB_ID``) on another host is this job's earlier run, killed at its preemption
        or node failure and requeued onto another node: gone (Slurm ends every process of a job it requeues)."""
        if rec.get("host") != socket.gethostname():
            job = os.environ.get("SLURM_JOB_ID")
            return False if job and rec.get("slurm_job_id") == job else None
        if rec.get("boot_id") and _boot_id() and rec["boot_id"] != _boot_id():
            return False
        ticks = _proc_start_ticks(int(rec.get("pid", -1)))
        return ticks is not None and (rec.get("start_ticks") is None or ticks == rec["start_ticks"])

    @classmethod
    def acquire(cls, run_dir: Path, warn: Callable[[str], None]) -> RunLock:
        run_dir = Path(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        path = run_dir / LOCK_FILE
        for _ in range(3):
            rec = cls._mine()
            try:
                fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                try:
                    held = json.loads(path.read_text())
                except (OSError, ValueError):
                    if time.time() - path.stat().st_mtime < 10:  # being written right now by another launch
                        raise RunLockError(f"{run_dir} is being claimed by another launch ({path})") from None
                    held = {}
                alive = cls.holder_alive(held) if held else False
                who = (
                    f"pid {held.get('pid')} on {held.get('host')}, started {held.get('started')}"
                    if held
                    else "an unreadable lock"
                )
                if alive or alive is None:
                    extra = (
                        "" if alive else " (on another host: cannot check it from here; remove the file if it is dead)"
                    )
                    raise RunLockError(f"{run_dir} is in use by {who}{extra}; lock {path}")
                warn(f"{path}: taking over a stale lock of {who} (that process is gone)")
                path.unlink(missing_ok=True)
                continue
            with os.fdopen(fd, "w") as f:
                json.dump(rec, f, sort_keys=True)
                f.flush()
                os.fsync(f.fileno())
            return cls(path, rec)
        raise RunLockError(f"{run_dir}: could not take {path} (contended)")

    def release(self) -> None:
        try:
            held = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return
        if held.get("pid") == self.record["pid"] and held.get("host") == self.record["host"]:
            self.path.unlink(missing_ok=True)


# -- bad shards --------------------------------------------------------------------------------------------
class BadDataError(RuntimeError):
    """A corrupt shard under ``bad_data: fail``, or more than ``max_bad_shards`` under ``skip``."""


class BadShards:
    """The corrupt shards skipped so far under ``bad_data: skip``, the same set on every rank after each
    :meth:`sync` (call it on every rank at the same steps)."""

    def __init__(self, max_bad: int, gather: Callable[[Any], list[Any]], known: list[str] | None = None):
        self.max_bad = max_bad
        self.gather = gather
        self.shards: set[str] = set(known or [])

    def sync(self, local: list[str], step: int) -> list[str]:
        """Merge every rank's ``local`` list; the newly seen shards (sorted). Raises :class:`BadDataError` on
        every rank alike once more than ``max_bad`` are known."""
        new = sorted(set().union(*map(set, self.gather(sorted(set(local) - self.shards)))) - self.shards)
        self.shards.update(new)
        if len(self.shards) > self.max_bad:
            raise BadDataError(
                f"step {step}: {len(self.shards)} corrupt shards skipped, more than max_bad_shards="
                f"{self.max_bad}: {sorted(self.shards)}"
            )
        return new
