"""DDS stays on loopback: while the stack drives, every socket of every node is bound to 127.0.0.1."""

from __future__ import annotations

import os

from stack_helpers import NodeRun, Probe

from mtd_ros.core.procstat import inet_sockets


def test_every_socket_of_a_running_stack_is_bound_to_loopback(tmp_path):
    probe = Probe()
    probe.subscribe("/mtd/observation")
    recorder = NodeRun.node("recorder", tmp_path, {"output": str(tmp_path / "bag")})
    decision = NodeRun.node("decision", tmp_path, {"policy": "constant:action=2", "wait_action_subscribers": 2})
    # realtime: one step a second, so the stack still drives when this probe (which the simulator does not wait
    # for) has found it; in lockstep the episodes could end before that
    sim = NodeRun.node("simulator", tmp_path, {"tasks": ["right"], "episodes": 1, "seed": 0, "wait_recorders": 1,
                                               "mode": "realtime"})
    nodes = (recorder, decision, sim)
    try:
        probe.spin_until(lambda: len(probe.received["/mtd/observation"]) >= 3, "the stack driving", procs=nodes)
        listed = {node.name: inet_sockets(node.proc.pid) for node in nodes}
        listed["test probe"] = inet_sockets(os.getpid())
        for name, sockets in listed.items():
            assert any(s.protocol == "udp" for s in sockets), f"{name}: no UDP socket found at all: {sockets}"
            off = [s for s in sockets if not s.loopback]
            assert not off, f"{name} has sockets bound off loopback: {off}"
        assert sim.wait() == 0, sim.log()
        assert decision.stop() == 0 and recorder.stop() == 0
    finally:
        for node in nodes:
            node.kill()
        probe.close()
