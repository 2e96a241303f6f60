"""The Dask sweep's safety and reporting: a frame task hands Dask plain data only (no live Dr.Jit
or Mitsuba object to be destroyed on the worker's event loop), and the client's Watch turns
worker events and states into incidents (a fake client: no cluster needed)."""
from __future__ import annotations

import pytest

from ssct_drjit.sweeps.cluster import _plain_frame, live_objects
from ssct_drjit.sweeps.watch import Incidents, Watch


class FakeClient:
    def __init__(self):
        self.workers = {"tcp://a": {"status": "running"}, "tcp://b": {"status": "running"}}
        self.restarted = []
        self.handler = None

    def subscribe_topic(self, topic, handler):
        self.handler = handler

    def scheduler_info(self, n_workers=-1):
        return {"workers": {k: dict(v) for k, v in self.workers.items()}}

    def restart_workers(self, workers, raise_for_error=True):
        self.restarted += workers

    def event(self, **msg):
        self.handler((0.0, msg))


class Clock:
    t = 0.0

    def __call__(self):
        return self.t


def watch_with(limits=None):
    client, clock, said = FakeClient(), Clock(), []
    return Watch(client, said.append, limits, clock=clock), client, clock, said


def test_a_clean_run_reports_nothing():
    w, client, clock, said = watch_with()
    for k in ("frame-x", "score-1", "score-2"):
        client.event(event="start", key=k, worker="tcp://a")
        clock.t += 1
        w.poll()
        client.event(event="done", key=k, worker="tcp://a", s=1.0)
    w.poll()
    assert w.incidents.clean and said == [] and not client.restarted
    assert w.incidents.summary() == "Dask: 0 task errors, 0 re-runs, 0 memory pauses, 0 workers lost, 0 stalls"


def test_errors_and_reruns_are_said_and_counted():
    w, client, clock, said = watch_with()
    client.event(event="start", key="frame-x", worker="tcp://a")
    client.event(event="error", key="frame-x", worker="tcp://a", error="RuntimeError: jit_registry_id")
    client.event(event="start", key="frame-x", worker="tcp://b")
    w.poll()
    assert len(w.incidents.errors) == 1 and "frame-x failed on tcp://a: RuntimeError" in said[0]
    assert len(w.incidents.reruns) == 1 and "try 2" in said[1]
    assert "1 task errors, 1 re-runs" in w.incidents.summary()


def test_a_memory_pause_and_a_lost_worker_are_said():
    w, client, clock, said = watch_with()
    w.poll()
    client.workers["tcp://a"].update(status="paused", metrics={"memory": 3 * 2 ** 30}, memory_limit=4 * 2 ** 30)
    client.event(event="start", key="score-1", worker="tcp://b")
    clock.t += 5
    w.poll()
    assert len(w.incidents.pauses) == 1 and "tcp://a paused: memory (3.0 of 4.0 GiB)" in said[-1]
    client.workers["tcp://a"]["status"] = "running"
    del client.workers["tcp://b"]
    clock.t += 5
    w.poll()
    assert "resumed" in said[-2] and "tcp://b left the cluster while running score-1" in said[-1]
    assert len(w.incidents.lost) == 1 and "score-1" not in w.running


def test_a_stalled_task_restarts_its_worker_once():
    w, client, clock, said = watch_with({"score": (10.0, 3.0)})
    client.event(event="start", key="score-1", worker="tcp://a")
    clock.t += 1
    w.poll()
    client.event(event="done", key="score-1", worker="tcp://a", s=5.0)
    client.event(event="start", key="score-2", worker="tcp://b")
    w.poll()
    assert w.limit("score") == 15.0         # 3 x the slowest so far, above the floor
    clock.t += 14
    w.poll()
    assert not client.restarted
    clock.t += 2
    w.poll()
    w.poll()
    assert client.restarted == ["tcp://b"] and len(w.incidents.stalls) == 1
    assert "score-2 has run 16 s on tcp://b, past its limit of 15 s" in said[-1]
    del client.workers["tcp://b"]           # the restarted worker leaves: not counted as lost
    clock.t += 5
    w.poll()
    assert not w.incidents.lost


def test_a_prepared_frame_is_plain_data(mi):
    """A real frame (scene, GBuffer, reference, masks; with a probe) has no live object once its
    scene is dropped; with the scene kept, the check names it."""
    from ssct_drjit.pipeline import FrameSpec, prepare_frame
    from ssct_drjit.reference import ReferenceParams
    spec = FrameSpec(scene="mirror-wall", roughness=0.2, res=(16, 12),
                     reference=ReferenceParams(spp_max=32, spp_batch=8, full_spp=4))
    frame = prepare_frame(spec, with_probe=True)
    assert frame.loaded is not None and frame.probe is not None
    assert live_objects(frame), "the check does not see the live scene"
    assert live_objects(_plain_frame(frame)) == [] and frame.loaded is None


def test_live_objects_finds_drjit_arrays_in_containers(mi):
    import drjit as dr
    import numpy as np
    Float = dr.llvm.Float
    assert live_objects({"a": [np.zeros(3), (1, Float(1.0))]}) == ["result['a'][1][1]: drjit.llvm.Float"]
    assert live_objects(Incidents()) == []
    with pytest.raises(RuntimeError, match=r"live objects: result.errors\[0\]: drjit.llvm.Float"):
        _plain_frame(Incidents(errors=[Float(1.0)]))
