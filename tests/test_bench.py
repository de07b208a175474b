"""scripts/bench sections 1-3 and 5 (middleware, lockstep, realtime, soak): a smoke run.

Checks the JSON keys and that the numbers are sane (no lost messages, positive round trips,
the loop's message counts), not how fast anything is. The bench's processes run with their
log messages blanked, as in test_rewording.py.
"""

import contextlib
import io
import json

from blanked_logs import blanked_pythonpath
import numpy as np
import pytest

from truss_bench.common import NODE_EXECUTOR
from truss_bench.role_processes import bracket_replica
from truss_bench.roles import lockstep_requests
from truss_bench.tools import bench

EXECUTORS = {'SingleThreadedExecutor', 'EventsExecutor'}


def test_replica_floor_is_the_mean_of_its_runs_and_none_if_one_failed():
    assert bracket_replica([{'us_per_step': 600.0}, {'us_per_step': 800.0}]) == {
        'runs': [{'us_per_step': 600.0}, {'us_per_step': 800.0}], 'us_per_step': 700.0,
        'error': None}
    failed = bracket_replica([{'us_per_step': 600.0},
                              {'us_per_step': None, 'error': 'plant still running'}])
    assert failed['us_per_step'] is None and failed['error'] == 'plant still running'


def test_replica_requests_as_the_plant_does():
    # requests at steps 0, 5, ..., below the number of states (plant_node._advance)
    assert lockstep_requests(1000, 5) == 200
    assert lockstep_requests(1001, 5) == 201
    assert lockstep_requests(1, 5) == 1


@pytest.fixture(scope='module')
def smoke_run(tmp_path_factory):
    """One bench run of the ROS sections at tiny sizes; (results JSON, stdout).

    Every process the bench starts runs with its log messages blanked
    (tests/blanked_logs.py): the figures below come from data, never from a log line.
    """
    out = tmp_path_factory.mktemp('bench') / 'results.json'
    out.write_text(json.dumps({'sections': {'core': {'kept': True}}}))
    printed = io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(printed):
        patch.setenv('PYTHONPATH', blanked_pythonpath())
        code = bench.main(['--sections', 'middleware', 'lockstep', 'realtime', 'soak',
                           '--round-trips', '60', '--messages', '500', '--periods', '0.5',
                           '--duration', '1', '--soak-states', '4000', '--out', str(out)])
    assert code == 0
    return json.loads(out.read_text()), printed.getvalue()


def test_the_floor_is_measured_with_the_nodes_own_executor():
    import inspect

    from truss_runtime.spin import spin_node
    default = inspect.signature(spin_node).parameters['executor_class'].default
    assert NODE_EXECUTOR == default.__name__


def test_results_are_merged_with_the_machine_state(smoke_run):
    doc, printed = smoke_run
    assert {'cpu_count', 'load_average', 'python'} <= set(doc['machine'])
    assert set(doc['sections']) == {'core', 'middleware', 'lockstep', 'realtime', 'soak'}
    assert doc['sections']['core'] == {'kept': True}
    for title in ('1. Middleware', '2. Lockstep', '3. Realtime'):
        assert f'## {title}' in printed


def test_middleware_round_trips_and_throughput(smoke_run):
    r = smoke_run[0]['sections']['middleware']
    assert {(p['ping'], p['echo']) for p in r['pairs']} == {
        (a, b) for a in EXECUTORS for b in EXECUTORS}
    for pair in r['pairs']:
        assert pair['count'] == 60, pair
        assert 0 < pair['min_us'] <= pair['p50_us'] <= pair['p99_us'] <= pair['max_us']
    assert r['floor_median_us'] > 0 and r['floor_executor'] == NODE_EXECUTOR
    assert r['single_threaded_median_us'] > 0
    assert {t['executor'] for t in r['throughput']} == EXECUTORS
    for t in r['throughput']:
        assert t['sent'] == 500 and t['received'] == 500 and t['lost'] == 0, t
        assert t['messages_per_second'] > 0
    assert all(e['exit_code'] == 0 for e in r['echo_processes']), r['echo_processes']


def test_lockstep_records_every_message(smoke_run):
    doc = smoke_run[0]['sections']
    r = doc['lockstep']
    assert r['exit_code'] == 0, r['stderr_tail']
    assert r['states_recorded'] == r['states_expected'] == 1000
    assert r['commands_recorded'] == r['commands_expected'] == r['control_steps'] == 200
    assert r['plant_counters']['timeouts'] == 0
    assert 0 < r['loop_seconds'] < r['wall_seconds']
    assert r['floor_round_trip_us'] == doc['middleware']['floor_median_us']
    assert r['floor_source'] == 'section 1 of this run'
    assert r['ratio_loop_to_floor'] > 0 and r['real_time_factor_loop'] > 0
    assert r['ratio_loop_to_single_threaded_floor'] > 0


def test_lockstep_replica_runs_in_the_same_section(smoke_run):
    r = smoke_run[0]['sections']['lockstep']
    replica = r['replica']
    assert replica['error'] is None, replica
    assert len(replica['runs']) == 2                 # before and after the loop
    for run in replica['runs']:
        assert run['exit_codes'] == {'recorder': 0, 'controller': 0, 'plant': 0}, run
        assert run['states_expected'] == r['states_expected']
        assert run['control_steps'] == r['control_steps']
        received = run['received']
        assert received['state'] == 1000 and received['command'] == received['status'] == 200
        assert 0 < received['clock'] <= 200          # /clock is keep-last-1: may skip some
        assert run['plant_counters']['commands_applied'] == 200
        assert run['controller_counters']['commands'] == 200
        assert run['us_per_step'] > 0
    assert r['replica_us_per_step'] == pytest.approx(
        sum(run['us_per_step'] for run in replica['runs']) / 2)
    assert r['loop_us_per_step'] > 0
    assert r['ratio_loop_to_replica'] == pytest.approx(
        r['loop_us_per_step'] / r['replica_us_per_step'])


def test_realtime_section_ran_and_reported_its_figures(smoke_run):
    """The section ran and filled in every figure.

    How good they are is scripts/bench's to print (the rates themselves are tested in
    test_realtime_loops.py).
    """
    r = smoke_run[0]['sections']['realtime']
    assert r['exit_codes'] == {'plant': 0, 'controller': 0}
    assert r['counters']['plant']['published'] > 0, r['counters']    # from its status file
    for key, nominal in (('state', 1000.0), ('command', 200.0)):
        assert r[key]['nominal_hz'] == pytest.approx(nominal)
        assert r[key]['rate_hz'] > 0, r[key]
        assert r[key]['jitter']['p50_us'] >= 0 and r[key]['jitter']['count'] > 0
    assert r['latency']['count'] > 0 and r['latency']['p50_us'] > 0
    assert isinstance(r['late_cycles']['plant'], int)
    assert isinstance(r['late_cycles']['controller'], int)


def test_soak_measures_every_process_and_records_every_message(smoke_run):
    r = smoke_run[0]['sections']['soak']
    assert r['exit_codes'] == {'truss_plant': 0, 'fuzzy_fl_controller': 0, 'mcap_recorder': 0}
    assert r['states_recorded'] == r['states_expected'] == 4000
    assert r['commands_recorded'] == r['commands_expected'] == 800
    assert set(r['memory']) == {'truss_plant', 'fuzzy_fl_controller', 'mcap_recorder'}
    for m in r['memory'].values():
        assert m['samples'] > 0 and 10.0 < m['start_mib'] <= m['max_mib'] < 2000.0


@pytest.mark.parametrize('floor', [False, True], ids=['peer', 'floor'])
def test_the_fair_c_peers_agree_with_the_engine_bit_for_bit_on_drawn_scenarios(floor):
    """Every scenario's x_final, x'_final, max |e|, snaps and divergence equal; sums 1e-12."""
    from fuzzy_fl_controller.core import batch
    from truss_bench import compiled_peer
    from truss_bench.common import paper_case
    if compiled_peer.compiler() is None:
        pytest.skip('no C compiler (cc, gcc or clang) on PATH: the peers are C programs built '
                    'at bench time, and the bench reports them as not run there')
    plant, cfg = paper_case('fuzzy')
    drawn = compiled_peer.draw(plant, 40, seed=3)
    drawn['initial_state'] = np.tile([0.3, 0.0], (40, 1))
    drawn['initial_state'][7] = [5.0, 0.0]    # beyond RK4's reach: diverges at sample 1
    result = batch.simulate_batch(batch.PlantBatch.from_config(plant, **drawn),
                                  batch.ControllerBatch.from_config(cfg, size=40), 3.0)
    assert result.metrics['diverged'][7] and not result.metrics['diverged'][:7].any()
    engine = compiled_peer.engine_outputs(result, plant, 3.0)
    with compiled_peer.built(compiled_peer.FAIR_FLAGS, floor) as peer:
        outputs = peer.run(plant, cfg, 3.0, drawn)['outputs']
    differing = compiled_peer.disagreements(engine, outputs, plant.steps_for_periods(3.0))
    assert set(differing) == ({'x_final', 'x_dot_final', 'max_abs_error'}
                              if floor else set(compiled_peer.OUTPUTS))
    assert not any(differing.values()), differing
