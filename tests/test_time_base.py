"""One time base for the stamps of every message; check_plant's stamp clause.

Realtime: stamps from the node clock (wall time, or /clock under use_sim_time); lockstep:
simulation time for all.
"""

import math
import time

import numpy as np
import pytest

from conftest import PAPER_YAML, spin_until

H = math.pi / 500.0                  # config/paper.yaml: tau per plant step


def _seconds(stamp) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


def _record_loop(ros_node):
    from truss_msgs.msg import ControllerStatus, ForceCommand, TrussState
    from truss_runtime.contract import COMMAND, LOOP_QOS, STATE, STATUS
    seen = {'state': [], 'command': [], 'status': []}
    for key, msg_type, topic, qos in (('state', TrussState, STATE.name, LOOP_QOS),
                                      ('command', ForceCommand, COMMAND.name, LOOP_QOS),
                                      ('status', ControllerStatus, STATUS.name, STATUS.qos)):
        ros_node.create_subscription(
            msg_type, topic, lambda m, key=key: seen[key].append((time.time(), m)), qos)
    return seen


def test_realtime_stamps_every_message_in_wall_time(ros_node, node_processes):
    """Realtime without use_sim_time stamps every message in wall time.

    States, commands and statuses all carry the node clock (wall time) at publication,
    within a second of their arrival; tau stays simulation time.
    """
    seen = _record_loop(ros_node)
    realtime = ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime')
    node_processes('fuzzy_fl_controller', 'controller_node', *realtime)
    node_processes('truss_plant', 'plant_node', *realtime, '-p', 'expected_subscribers:=2')
    assert spin_until(ros_node, lambda: len(seen['status']) > 30, 30.0), \
        {k: len(v) for k, v in seen.items()}
    for key, received in seen.items():
        lag = np.array([arrival - _seconds(m.header.stamp) for arrival, m in received])
        assert np.all(lag > -0.05) and np.all(lag < 1.0), (key, lag.min(), lag.max())
    states = [m for _, m in seen['state']]
    assert all(m.tau == m.step * H for m in states)            # simulation time in tau
    stamps = np.array([_seconds(m.header.stamp) for m in states])
    assert np.all(np.diff(stamps) > 0)


def test_realtime_under_use_sim_time_stamps_in_simulation_time(ros_node, node_processes):
    """Realtime with use_sim_time on both nodes stamps in simulation time.

    The plant is the /clock source and stamps tau seconds_per_tau; the controller follows
    /clock: one time base, simulation time.
    """
    seen = _record_loop(ros_node)
    args = ('--params-file', PAPER_YAML, '-p', 'time_mode:=realtime', '-p',
            'use_sim_time:=true')
    node_processes('fuzzy_fl_controller', 'controller_node', *args)
    node_processes('truss_plant', 'plant_node', *args, '-p', 'expected_subscribers:=2')
    assert spin_until(ros_node, lambda: len(seen['status']) > 30, 30.0), \
        {k: len(v) for k, v in seen.items()}
    states = [m for _, m in seen['state']]
    for m in states:
        assert _seconds(m.header.stamp) == pytest.approx(m.tau, abs=1e-9)   # seconds_per_tau 1
    newest_state = max(_seconds(m.header.stamp) for m in states)
    for key in ('command', 'status'):
        for _, m in seen[key][-20:]:
            assert 0.0 < _seconds(m.header.stamp) <= newest_state + 1e-6, key


def test_lockstep_stamps_every_message_in_simulation_time(ros_node, node_processes):
    """Lockstep: a state's stamp is tau seconds_per_tau.

    A command and its status carry the stamp of the request they answer.
    """
    seen = _record_loop(ros_node)
    args = ('--params-file', PAPER_YAML, '-p', 'seconds_per_tau:=2.0')
    node_processes('fuzzy_fl_controller', 'controller_node', *args,
                   '-p', 'expected_subscribers:=2')
    node_processes('truss_plant', 'plant_node', *args, '-p', 'expected_subscribers:=2',
                   '-p', 'periods:=1.0')
    assert spin_until(ros_node, lambda: len(seen['state']) >= 2000
                      and min(len(seen['command']), len(seen['status'])) >= 400, 60.0), \
        {k: len(v) for k, v in seen.items()}
    states = {m.step: m for _, m in seen['state']}
    for m in states.values():
        assert _seconds(m.header.stamp) == pytest.approx(2.0 * m.tau, abs=1e-9)
    for key in ('command', 'status'):
        for _, m in seen[key]:
            assert m.header.stamp == states[m.step].header.stamp, key


def test_check_plant_stamp_clause_follows_the_time_base():
    """The stamp clause of check_plant follows the time base of the stamps.

    Realtime wall-time stamps pass when they match the source timestamps and fail when a
    stamp is off; simulation-time stamps are held to tau seconds_per_tau.
    """
    from truss_msgs.msg import TrussState
    from truss_plant.check_plant import Observation, Timing, clause_monotonic, stamp_basis
    timing = Timing(h=H, decimation=5, seconds_per_tau=1.0, time_mode='realtime',
                    lockstep_timeout=1.0)

    def observation(stamps_ns, sent_ns):
        obs = Observation(mode='realtime')
        for k, (stamp, sent) in enumerate(zip(stamps_ns, sent_ns)):
            m = TrussState(step=k, tau=k * H)
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(int(stamp), 10**9)
            obs.states.append((sent + 100_000, m))
            obs.sent.append(sent)
        return obs

    wall0 = 1_797_000_000 * 10**9
    sent = [wall0 + int(k * H * 1e9) + 30_000 * (k % 3) for k in range(200)]
    wall_stamps = [s - 50_000 for s in sent]                  # taken 50 us before the write
    obs = observation(wall_stamps, sent)
    assert stamp_basis(obs) == 'wall'
    clause = clause_monotonic(obs, timing)
    assert clause.passed, clause.measured
    file_says_lockstep = Timing(h=H, decimation=5, seconds_per_tau=1.0, time_mode='lockstep',
                                lockstep_timeout=1.0)
    assert clause_monotonic(obs, file_says_lockstep).passed    # the observed mode decides
    late = [s + (30_000_000 if k >= 100 else 0)               # increasing, 30 ms off
            for k, s in enumerate(wall_stamps)]
    clause = clause_monotonic(observation(late, sent), timing)
    assert not clause.passed and 'off wall time' in clause.measured, clause.measured
    sim_stamps = [k * H * 1e9 for k in range(200)]            # a plant on its own /clock
    obs = observation(sim_stamps, sent)
    assert stamp_basis(obs) == 'simulation'
    assert clause_monotonic(obs, timing).passed
