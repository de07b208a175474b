"""scripts/check_plant against the simulated plant (both time modes) and a broken plant."""

import json
import math
import os
import subprocess
import sys

import pytest

from conftest import PAPER_YAML, ROOT, report_failed_attempt
from truss_runtime.contract import COMMAND, STATE

CLAUSES = ['topic types', 'qos', 'rate', 'jitter', 'monotonic', 'command response',
           'handshake']
TIMING_CLAUSES = {'rate', 'jitter'}           # the ones a loaded machine can fail
BROKEN_PLANT = os.path.join(ROOT, 'tests', 'broken_plant.py')
# h = pi / 500 tau per plant step; this scale makes it 10 ms of wall time (plant at 100 Hz),
# a rate whose default jitter bound (5 ms) a loaded two-core machine holds
SECONDS_PER_TAU_100HZ = 0.01 / (math.pi / 500.0)


def check_plant(tmp_path, *args, timeout=90):
    """Run the check as a subprocess; (exit code, report dict or None, stdout + stderr)."""
    report = tmp_path / 'report.json'
    cmd = [sys.executable, '-m', 'truss_plant.tools.check_plant', '--params',
           PAPER_YAML, '--json', str(report), *args]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    data = json.loads(report.read_text()) if report.exists() else None
    return result.returncode, data, result.stdout + result.stderr


def verdicts(report):
    return {c['name']: c['passed'] for c in report['clauses']}


def check_realtime_plant(tmp_path, *args):
    """Run check_plant against a realtime plant; (exit code, report, output) of the last try.

    A window where only the timing clauses failed (the machine's load) is measured once more,
    the failed attempt reported (a RetriedAttempt warning).
    """
    attempts = 2
    for attempt in range(1, attempts + 1):
        code, report, out = check_plant(tmp_path, *args)
        failed = [name for name, ok in verdicts(report).items() if not ok] if report else None
        if attempt == attempts or not failed or not set(failed) <= TIMING_CLAUSES:
            return code, report, out
        measured = {c['name']: c['measured'] for c in report['clauses'] if not c['passed']}
        report_failed_attempt('realtime check_plant', attempt, attempts, str(measured))


def test_simulated_plant_conforms_in_lockstep(node_processes, tmp_path):
    node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                   '-p', 'expected_subscribers:=1')
    code, report, out = check_plant(tmp_path, '--duration', '3')
    assert code == 0, out
    assert report['mode'] == 'lockstep' and report['passed'], out
    assert list(verdicts(report)) == CLAUSES
    assert all(verdicts(report).values()), out
    assert 'PASS (all clauses)' in out
    by_name = {c['name']: c for c in report['clauses']}
    assert by_name['jitter']['note'] == 'n/a'
    assert '0 states within 0.3 s' in by_name['handshake']['measured']


def test_a_realtime_plant_conforms_with_the_mode_found_from_its_states(node_processes,
                                                                     tmp_path):
    """Check a realtime plant_node with --mode auto and the default config/paper.yaml.

    The file says lockstep: every clause, the stamps' time base included, uses the mode found
    from the states. (test_udp_device.py checks a realtime driver at 100 Hz, its timing given
    with --set.)
    """
    node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                   '-p', 'expected_subscribers:=1', '-p', 'time_mode:=realtime')
    # The default bound (half a period) does not survive other suites sharing the two
    # cores: a stalled tick of the plant is caught up with two states at once, |dt - period|
    # = one period. 1.5 periods (h = pi/500 s) tolerates such bursts, not longer stalls; the
    # default bound itself is tested on synthetic arrivals below.
    code, report, out = check_realtime_plant(tmp_path, '--duration', '3', '--max-jitter-us',
                                             repr(1.5 * math.pi / 500 * 1e6))
    assert code == 0, out
    assert report['mode'] == 'realtime' and report['timing']['time_mode'] == 'lockstep', out
    assert all(verdicts(report).values()), out
    rate = next(c for c in report['clauses'] if c['name'] == 'rate')
    assert rate['requirement'].startswith(f'{500 / math.pi:.6g} Hz'), rate
    monotonic = next(c for c in report['clauses'] if c['name'] == 'monotonic')
    assert monotonic['passed'] and 'stamps off wall time' in monotonic['measured'], out
    assert 'note: the parameter file says time_mode lockstep' in out


@pytest.mark.parametrize('namespace_args', [
    ('--namespace', '/rig_a'),
    ('--ros-args', '-r', '__ns:=/rig_a'),
])
def test_a_plant_in_a_namespace_is_checked_there(node_processes, tmp_path, namespace_args):
    node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                   '-r', '__ns:=/rig_a', '-p', 'expected_subscribers:=1')
    code, report, out = check_plant(tmp_path, '--duration', '1', *namespace_args)
    assert code == 0, out
    assert report['mode'] == 'lockstep' and report['namespace'] == '/rig_a', out
    assert all(verdicts(report).values()), out
    types = next(c for c in report['clauses'] if c['name'] == 'topic types')
    assert types['measured'].startswith(f"{STATE.resolve('/rig_a')}: {STATE.type_name} "
                                        '(1 publisher(s): /rig_a/truss_plant)'), out


def test_the_default_namespace_is_not_a_namespaced_plant(node_processes, tmp_path):
    node_processes('truss_plant', 'plant_node', '--params-file', PAPER_YAML,
                   '-r', '__ns:=/rig_a', '-p', 'expected_subscribers:=1')
    code, report, out = check_plant(tmp_path, '--timeout', '1')
    assert code == 1 and not any(verdicts(report).values()), out
    assert f'no publisher on {STATE.resolve()} within 1 s' in out


def test_the_namespace_is_given_once(tmp_path):
    code, report, out = check_plant(tmp_path, '--namespace', '/rig_a',
                                    '--ros-args', '-r', '__ns:=/rig_b')
    assert code == 2 and report is None
    assert 'give the namespace once' in out


@pytest.mark.parametrize('faults, failing', [
    ('qos,stamp,force', {'qos', 'monotonic', 'command response'}),
    ('skip', {'monotonic', 'handshake'}),
    ('anystep', {'handshake', 'command response'}),
])
def test_broken_plant_fails_exactly_the_broken_clauses(tmp_path, faults, failing):
    log = open(tmp_path / 'broken_plant.log', 'wb')
    plant = subprocess.Popen([sys.executable, BROKEN_PLANT, '--faults', faults], stdout=log,
                             stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
    log.close()
    try:
        code, report, out = check_plant(tmp_path, '--duration', '2')
    finally:
        plant.terminate()
        plant.wait(10)
    assert code == 1, out
    assert report['mode'] == 'lockstep' and not report['passed']
    assert {name for name, ok in verdicts(report).items() if not ok} == failing, out
    assert f"FAIL ({len(failing)} of 7" in out


def test_no_plant_fails_every_clause(tmp_path):
    code, report, out = check_plant(tmp_path, '--timeout', '1')
    assert code == 1, out
    assert not any(verdicts(report).values())
    assert f'no publisher on {STATE.resolve()} within 1 s' in out


def test_refuses_to_run_next_to_a_controller(ros_node, tmp_path):
    from truss_msgs.msg import ForceCommand
    ros_node.create_publisher(ForceCommand, COMMAND.name, 10)
    code, report, out = check_plant(tmp_path, '--timeout', '3')
    assert code == 2 and report is None
    assert f'/test_probe publishes {COMMAND.resolve()}: stop the controller first' in out


@pytest.mark.parametrize('args, message', [
    (['--duration', '0'], "argument --duration: '0' must be a positive finite number"),
    (['--timeout', 'soon'], "argument --timeout: 'soon' is not a number"),
    (['--mode', 'fast'], "argument --mode: invalid choice: 'fast'"),
    (['--set', 'truss_plant.omega=-1'], 'omega'),
    (['--set', 'truss_plant.plant_rate_factor=999.0'],
     'plant_rate_factor / control_rate_factor = 999 / 200'),
    (['--params', '/nonexistent.yaml'], 'cannot read parameter file /nonexistent.yaml'),
    (['--ros-args', '-r', '__ns:=bad-ns'], 'bad ROS arguments'),
    (['--namespace', '/'], "argument --namespace: '/' is not a namespace"),
])
def test_bad_usage_exits_2_naming_the_problem(tmp_path, args, message):
    code, report, out = check_plant(tmp_path, *args)
    assert code == 2 and report is None
    assert message in out


def test_help_says_no_controller_may_run():
    result = subprocess.run([sys.executable, '-m', 'truss_plant.tools.check_plant',
                             '--help'], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0
    assert 'no controller may run at the same time' in ' '.join(result.stdout.split())


def _realtime_observation(intervals_us):
    """Return a realtime Observation whose states arrive after the given intervals (us)."""
    from truss_msgs.msg import TrussState
    from truss_plant.check_plant import Observation
    t = [10**18]
    for dt in intervals_us:
        t.append(t[-1] + int(dt * 1000))
    obs = Observation(mode='realtime', window=(t[0], t[-1] + 1))
    obs.states = [(a, TrussState(step=k)) for k, a in enumerate(t)]
    obs.sent = list(t)
    return obs


def test_jitter_default_bound_is_half_a_period():
    from truss_plant.check_plant import Timing, clause_jitter, clause_rate
    timing = Timing(h=math.pi / 500, decimation=5, seconds_per_tau=SECONDS_PER_TAU_100HZ,
                    time_mode='realtime', lockstep_timeout=1.0)
    steady = [10000 + (400 if k % 2 else -400) for k in range(500)]
    assert clause_jitter(_realtime_observation(steady), timing, None).passed
    assert clause_rate(_realtime_observation(steady), timing).passed
    # 2 % of the ticks caught up late: a burst of two states each
    bursty = list(steady)
    for k in range(0, 500, 50):
        bursty[k], bursty[k + 1] = 20000, 0
    jitter = clause_jitter(_realtime_observation(bursty), timing, None)
    assert not jitter.passed and jitter.requirement.endswith('< 5000 us')
    assert clause_jitter(_realtime_observation(bursty), timing, 15000.0).passed
    assert clause_rate(_realtime_observation(bursty), timing).passed
    slow = [10300] * 500                         # 3 % slow: rate fails, jitter does not
    assert not clause_rate(_realtime_observation(slow), timing).passed
    assert clause_jitter(_realtime_observation(slow), timing, None).passed


def test_timing_comes_from_a_driver_parameter_file_too(tmp_path):
    """A driver's own parameters in the file are passed over; the timing is the plant's."""
    from truss_plant.check_plant import load_timing
    params = tmp_path / 'driver.yaml'
    params.write_text('/**:\n  ros__parameters:\n    omega: 0.5\n'
                      'truss_plant:\n  ros__parameters:\n    plant_rate_factor: 1000.0\n'
                      '    sensor_noise: [0.001, 0.002]\n    encoder_port: /dev/ttyUSB0\n')
    timing = load_timing(str(params), ["/**.time_mode='realtime'"])
    assert timing.h == pytest.approx(math.pi / 500.0, rel=1e-15)
    assert timing.decimation == 5 and timing.time_mode == 'realtime'
