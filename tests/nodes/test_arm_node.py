"""The arm node with the twin as its driver, over a real zenoh session on loopback:
commands move the twin, malformed payloads are counted and never stop the node, and the
watchdog holds position when commands stop."""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator

import numpy as np
import pytest
import zenoh

from robograsp.bus.protocol import ArmCommand, ArmState, Keys
from robograsp.bus.receiver import Inbox
from robograsp.bus.session import BusConfig, open_session
from robograsp.hardware.sim_arm import SimArmConfig, SimArmDriver
from robograsp.nodes.arm_node import WATCHDOG_FAULT, ArmNode, ArmNodeConfig
from robograsp.nodes.remote_arm import RemoteArm
from robograsp.sim.robot_spec import load_robot_spec
from tests.teleop_app.conftest import free_port


@pytest.fixture
def bus() -> Iterator[tuple[zenoh.Session, zenoh.Session, Keys]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    prefix = f"test-{uuid.uuid4().hex[:12]}"
    hub = open_session(BusConfig(prefix, listen=(endpoint,)))
    node = open_session(BusConfig.node(prefix, connect=(endpoint,)))
    try:
        yield hub, node, Keys(prefix)
    finally:
        node.close()
        hub.close()


def _wait(predicate, timeout: float = 10.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


def test_commands_malformed_payloads_and_watchdog(bus) -> None:  # type: ignore[no-untyped-def]
    app, node_session, keys = bus
    spec = load_robot_spec("rg6")
    driver = SimArmDriver(spec, SimArmConfig("pick_big"))
    node = ArmNode(node_session, keys, driver, ArmNodeConfig("rg6", command_timeout=0.2))
    seen: list[ArmState] = []  # every state, so checks do not race the node's next one
    state = Inbox(app, keys.arm_state("rg6"), lambda raw: ArmState.decode(raw, 6),
                  seen.append)
    node.start()
    try:
        _wait(lambda: state.latest() is not None)
        assert WATCHDOG_FAULT in state.latest().message.faults  # never commanded: holding
        q0 = state.latest().message.q
        pub = app.declare_publisher(keys.arm_command("rg6"))
        target = q0 + np.array([0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
        garbage = [b"{", b'{"v": 9, "type": "arm_command"}',
                   ArmCommand(np.zeros(5), 0.0, 0, 0.0).encode(),  # wrong joint count
                   b'{"v":1,"type":"arm_command","seq":0,"stamp":0,"gripper":0,'
                   b'"q":[NaN,0,0,0,0,0]}']
        for i in range(60):
            pub.put(ArmCommand(target, 0.0, i, time.time()).encode())
            if i < len(garbage):
                pub.put(garbage[i])
            time.sleep(0.01)
        _wait(lambda: abs(state.latest().message.q[0] - target[0]) < 0.01)
        _wait(lambda: any(s.command_seq == 59 for s in list(seen)))
        # While commands flowed the node was not holding (the last one reported applied).
        assert any(s.command_seq == 59 and WATCHDOG_FAULT not in s.faults for s in list(seen))
        assert node.rejected == len(garbage) and node.applied == 60
        # Commands stop: within the timeout the node holds where the arm is.
        _wait(lambda: WATCHDOG_FAULT in state.latest().message.faults, timeout=1.0)
        held = state.latest().message.q
        time.sleep(0.3)
        np.testing.assert_allclose(state.latest().message.q, held, atol=1e-3)
        assert state.rate() > 20 and state.rejected == 0
    finally:
        node.stop()
        state.close()


def test_bus_config_keeps_the_arm_off_the_lan_by_default() -> None:
    from robograsp.errors import ConfigError

    assert BusConfig.hub().listen == ("tcp/127.0.0.1:7447",)
    assert BusConfig.node().connect == ("tcp/127.0.0.1:7447",)
    with pytest.raises(ConfigError, match="--zenoh-config"):
        BusConfig(listen=("tcp/0.0.0.0:7447",))
    with pytest.raises(ConfigError, match="not a zenoh endpoint"):
        BusConfig(connect=("192.168.1.2:7447",))


def test_a_restarted_arm_is_ready_only_on_state_from_its_new_life(bus) -> None:  # type: ignore[no-untyped-def]
    """An arm node killed and back before its last state went stale: the app's RemoteArm
    must not count it ready (and the loop must not re-seed) on the dead node's last pose,
    or the loop would command the restarted arm back to where the old one was. Here the
    second life is the bus protocol spoken by hand, so the moment between its token and
    its first state can be held open; `stale_after` is 5 s so a loaded machine cannot
    let the old state expire first and pass the check for the wrong reason."""
    app, node_session, keys = bus
    spec = load_robot_spec("rg6")
    remote = RemoteArm(spec, app, keys, SimArmConfig("pick_big"), stale_after=5.0)
    remote.start()
    node = ArmNode(node_session, keys, SimArmDriver(spec, SimArmConfig("pick_big")),
                   ArmNodeConfig("rg6"))
    node.start()
    try:
        _wait(lambda: remote.ready)
        home = remote.read().q.copy()
        moved = home + np.array([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
        for _ in range(40):
            remote.command(moved, 0.0)
            time.sleep(0.01)
        _wait(lambda: abs(remote.read().q[0] - moved[0]) < 0.02)
        node.stop()  # the old life ends: token gone, no more state
        _wait(lambda: not remote.alive)
        assert not remote.ready
        token = node_session.liveliness().declare_token(keys.arm_alive("rg6"))
        try:
            _wait(lambda: remote.alive)
            # Alive again, and the old pose only 0.x s old: still not ready.
            assert remote.read().q[0] == pytest.approx(moved[0], abs=0.02)
            assert not remote.ready, "ready on the dead node's last state"
            before = remote.dropped
            remote.command(moved, 0.0)
            assert remote.dropped == before + 1  # nothing sent to it yet
            pub = node_session.declare_publisher(keys.arm_state("rg6"))
            pub.put(ArmState(home, 0.0, 0, time.time()).encode())
            _wait(lambda: remote.ready)
            np.testing.assert_allclose(remote.read().q, home, atol=1e-9)
            pub.undeclare()
        finally:
            token.undeclare()
    finally:
        node.stop()
        remote.stop()
