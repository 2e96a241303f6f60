"""What a Dask sweep would otherwise hide: task errors and re-runs on the workers, workers that
pause for memory or leave, and tasks stalled past a limit (their worker is restarted, so the
task re-runs). Workers report each task's start, end and error as events (`task_event`); the
client's `Watch` turns them, and the scheduler's view of its workers, into one line each and a
summary (`Incidents`).
"""
from __future__ import annotations

import collections
import time
from dataclasses import dataclass, field

TOPIC = "ssct-sweep"
POLL_S = 2.0                 # how often the driver asks the scheduler for its workers' state
# A task is stalled once it has run past max(floor, factor x the slowest of its kind so far):
# a frame's reference may take many minutes; a score takes seconds (bench/results/dask_sweep.md).
STALL_LIMITS = {"frame": (1800.0, 5.0), "score": (300.0, 10.0)}


def one_line(e: BaseException) -> str:
    """`Type: message`, on one line."""
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__


def task_event(event: str, **info) -> None:
    """On a worker: log one of this task's events (start, done, error) for the client's Watch."""
    from distributed import get_worker
    w = get_worker()
    w.log_event(TOPIC, {"event": event, "key": str(w.get_current_task()), **info})


def task_kind(key: str) -> str:
    """'frame' or 'score', from the task key (`frame-...`, `score-...`)."""
    return str(key).split("-", 1)[0]


@dataclass
class Incidents:
    """Everything a Dask sweep reported: one line each."""
    errors: list = field(default_factory=list)   # a task raised on a worker (the scheduler re-runs it while retries last)
    reruns: list = field(default_factory=list)   # a task started again (after an error, a lost or a restarted worker)
    pauses: list = field(default_factory=list)   # a worker paused for memory
    lost: list = field(default_factory=list)     # a worker left the cluster mid-sweep
    stalls: list = field(default_factory=list)   # a task past its limit; its worker was restarted

    def summary(self) -> str:
        parts = [f"{len(v)} {name}" for name, v in (("task errors", self.errors), ("re-runs", self.reruns),
                                                    ("memory pauses", self.pauses), ("workers lost", self.lost),
                                                    ("stalls", self.stalls))]
        return "Dask: " + ", ".join(parts)

    @property
    def clean(self) -> bool:
        return not (self.errors or self.reruns or self.pauses or self.lost or self.stalls)


class Watch:
    """The client's view of a running sweep. `poll()` from the driver's loop: it drains the
    workers' task events, checks the workers' state every POLL_S and restarts the worker of a
    stalled task. `say(line)` prints each incident as it happens."""

    def __init__(self, client, say, limits=None, clock=time.monotonic):
        self.client, self.say, self.clock = client, say, clock
        self.limits = dict(STALL_LIMITS, **(limits or {}))
        self.incidents = Incidents()
        self.events = collections.deque()     # appended on the client's event loop, drained by poll()
        self.running: dict[str, tuple[str, float]] = {}    # key -> (worker, client time it started)
        self.starts = collections.Counter()
        self.slowest: dict[str, float] = {}   # kind -> longest finished task, seconds
        self.restarted: set[str] = set()      # stalled tasks whose worker was restarted
        self.restarted_workers: set[str] = set()
        self.workers: dict[str, str] | None = None     # address -> status, at the last check
        self.checked = -float("inf")
        client.subscribe_topic(TOPIC, self.events.append)

    def limit(self, kind: str) -> float:
        floor, factor = self.limits.get(kind, (1800.0, 5.0))
        return max(floor, factor * self.slowest.get(kind, 0.0))

    def poll(self) -> None:
        now = self.clock()
        while self.events:
            _, msg = self.events.popleft()
            self._event(msg, now)
        if now - self.checked >= POLL_S:
            self.checked = now
            self._check_workers()
        for key, (worker, t0) in list(self.running.items()):
            limit = self.limit(task_kind(key))
            if now - t0 > limit and key not in self.restarted:
                self.restarted.add(key)
                line = (f"{key} has run {now - t0:.0f} s on {worker}, past its limit of {limit:.0f} s: "
                        f"restarting that worker, the task re-runs")
                self.incidents.stalls.append(line)
                self.say(f"Dask: {line}")
                self.running.pop(key)
                self.restarted_workers.add(worker)
                self.client.restart_workers([worker], raise_for_error=False)

    def _event(self, msg: dict, now: float) -> None:
        key, worker, event = msg.get("key"), msg.get("worker", "?"), msg.get("event")
        if event == "start":
            self.starts[key] += 1
            self.running[key] = (worker, now)
            if self.starts[key] > 1:
                line = f"{key} started again (try {self.starts[key]}) on {worker}"
                self.incidents.reruns.append(line)
                self.say(f"Dask: {line}")
        elif event == "done":
            self.running.pop(key, None)
            kind = task_kind(key)
            self.slowest[kind] = max(self.slowest.get(kind, 0.0), float(msg.get("s", 0.0)))
        elif event == "error":
            self.running.pop(key, None)
            line = f"{key} failed on {worker}: {msg.get('error')}"
            self.incidents.errors.append(line)
            self.say(f"Dask: {line}")

    def _check_workers(self) -> None:
        try:
            info = self.client.scheduler_info(n_workers=-1)["workers"]
        except Exception as e:      # the scheduler busy or gone: the futures will say so
            self.say(f"Dask: cannot read the workers' state ({one_line(e)})")
            return
        now = {addr: str(w.get("status", "running")) for addr, w in info.items()}
        before = self.workers or {}
        for addr, status in now.items():
            was = before.get(addr)
            if status == "paused" and was != "paused":
                m = info[addr].get("metrics", {}).get("memory")
                limit = info[addr].get("memory_limit")
                use = f" ({m / 2 ** 30:.1f} of {limit / 2 ** 30:.1f} GiB)" if m and limit else ""
                line = f"worker {addr} paused: memory{use} past Dask's pause fraction; its tasks wait"
                self.incidents.pauses.append(line)
                self.say(f"Dask: {line}")
            elif was == "paused" and status != "paused":
                self.say(f"Dask: worker {addr} resumed")
        if self.workers is not None:
            for addr in before.keys() - now.keys() - self.restarted_workers:
                held = [k for k, (w, _) in self.running.items() if w == addr]
                line = f"worker {addr} left the cluster" + (f" while running {', '.join(held)}" if held else "")
                self.incidents.lost.append(line)
                self.say(f"Dask: {line}")
                for k in held:
                    self.running.pop(k)
        self.workers = now
