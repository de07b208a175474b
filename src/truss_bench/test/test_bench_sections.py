"""The bench's offline sections and its solve_ivp peer."""

import json

import numpy as np
import pytest

from fuzzy_fl_controller.core.closed_loop import simulate
from fuzzy_fl_controller.core.controller import Controller, ControllerConfig
from truss_plant.core.model import PlantConfig

PLANT = PlantConfig.from_dict({})
CONTROLLER = ControllerConfig.from_dict({})


def test_solve_ivp_peer_holds_the_force_per_interval_like_the_core():
    pytest.importorskip('scipy')
    from truss_bench.core import ivp_closed_loop
    ref = simulate(PLANT, Controller(CONTROLLER), 1)
    x, v, force, nfev = ivp_closed_loop(PLANT, Controller(CONTROLLER), 1,
                                        'DOP853', 1e-12, 1e-14)
    assert nfev > 0
    held = force[1:1 + 5 * ((len(force) - 1) // 5)].reshape(-1, 5)   # u held per interval
    assert force[0] == 0.0 and np.all(held == held[:, :1])
    np.testing.assert_allclose(force, ref.force, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x, ref.x, rtol=0, atol=1e-11)
    np.testing.assert_allclose(v, ref.x_dot, rtol=0, atol=1e-11)


def test_bench_writes_sections_and_machine_state(tmp_path, capsys):
    from truss_bench.tools import bench
    out = tmp_path / 'bench' / 'results.json'
    out.parent.mkdir()
    out.write_text(json.dumps({'sections': {'lockstep': {'kept': True}}}))
    assert bench.main(['--sections', 'core', 'sweep', '--quick', '--sizes', '1', '--methods',
                       '--sweep-scenarios', '20', '--out', str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc['sections']['lockstep'] == {'kept': True}          # other sections kept
    core = doc['sections']['core']
    assert core['scalar']['runs_per_second'] > 0
    assert [b['M'] for b in core['batch']] == [1]
    assert {'load_average', 'cpu_count', 'python', 'numpy'} <= set(doc['machine'])
    printed = capsys.readouterr().out
    assert 'runs/s' in printed and 'beside the fair C peer' in printed
    assert core['peer']['flags'] == ['-O3', '-march=native', '-fno-math-errno',
                                     '-ffp-contract=off']
    assert core['batch'][0]['disagreements'] and not any(core['batch'][0]['disagreements']
                                                         .values())
    assert [x['name'] for x in core['extra_builds']] == ['peer, the earlier build',
                                                          'structure-of-arrays floor']
    assert core['jit']['cold_seconds'] > 0
    sweep_section = doc['sections']['sweep']
    assert sweep_section['ratio_dask_to_best_in_process'] > 0
    assert sweep_section['seconds_10k_40'] > 0 and sweep_section['scenarios'] == 20
    assert set(doc['sections']) == {'lockstep', 'core', 'sweep'}    # only what was asked


def test_lockstep_takes_the_floor_of_this_run_else_of_the_results_file(tmp_path):
    from truss_bench.common import NODE_EXECUTOR
    from truss_bench.lockstep import Floor, find_floor
    results = tmp_path / 'results.json'
    assert find_floor(None, str(results)) == Floor()                 # nothing measured
    earlier = {'floor_executor': NODE_EXECUTOR, 'floor_median_us': 300.0,
               'single_threaded_median_us': 500.0, 'timestamp': 'then'}
    results.write_text(json.dumps({'sections': {'middleware': earlier}}))
    assert find_floor(None, str(results)) == Floor(300.0, 500.0,
                                                   'section 1 of an earlier run (then)')
    assert find_floor({'floor_median_us': 200.0}, str(results)) == Floor(
        200.0, None, 'section 1 of this run')
    results.write_text(json.dumps({'sections': {'middleware': dict(
        earlier, floor_executor='SingleThreadedExecutor')}}))
    assert find_floor(None, str(results)) == Floor()       # another executor: not the floor


def test_quick_options_shrink_every_section_and_keep_the_rest():
    from truss_bench.sections import BenchOptions
    from truss_bench.tools.bench import parse_options
    quick = parse_options(['--quick', '--sections', 'core', '--sizes', '1', '1000'])
    assert quick == BenchOptions(sections=('core',), sizes=(1,), periods=2.0, repeat=1,
                                 round_trips=300, messages=3000, duration=3.0,
                                 soak_states=20000, sweep_scenarios=200, law_scenarios=100,
                                 ceiling_rates=(1000.0,), ceiling_duration=1.0, hogs=0)
    assert parse_options(['--methods']).methods == ()


def test_the_laws_section_times_every_registered_law_through_kernel_and_fallback(monkeypatch):
    """Give every registered law a row: kernel (if it has a branch there) and fallback.

    A law without a branch in the kernel, as a plugin's, gets the fallback only.
    """
    from fuzzy_fl_controller.core.laws import ControlLaw, LawStep, registry
    from truss_bench import laws

    class Hold(ControlLaw):
        """u = 0 without a kernel branch, as a plugin's law."""

        def step(self, x, x_dot):
            error = x - self.config.x_desired[0]
            return LawStep(0.0, error, x_dot, error + x_dot)

    table = dict(registry.BUILTIN, hold_bench=Hold)
    monkeypatch.setattr(registry, 'registered', lambda: table)
    result = laws.run(laws.Options(periods=0.2, scenarios=3, fallback_scenarios=1, repeat=1))
    json.dumps(result)                                      # JSON-able, for results.json
    assert result['steps_per_run'] == 400
    assert [r['law'] for r in result['laws']] == list(table)
    for r in result['laws']:
        fallback, kernel = r['fallback'], r['kernel']
        assert fallback['scenarios'] == 1 and fallback['ns_per_scenario_step'] > 0
        if r['law'] == 'hold_bench':
            assert kernel is None and r['fallback_over_kernel'] is None
            assert 'no kernel branch' in fallback['how']
            continue
        assert kernel['scenarios'] == 3 and kernel['ns_per_scenario_step'] > 0
        assert 'scalar_reference' in fallback['how']
        assert r['fallback_over_kernel'] == pytest.approx(
            fallback['ns_per_scenario_step'] / kernel['ns_per_scenario_step'])
    text = laws.table(result)
    assert '| hold_bench | no kernel branch | 1, ' in text
    assert text.count(' x |') == len(registry.BUILTIN)


def test_period_figures_count_late_periods_losses_and_the_rule():
    import numpy as np

    from truss_bench import ceiling
    period_ns = 1_000_000                                  # 1 kHz
    stamps = np.arange(0, 1000) * period_ns
    stamps[500:] += 2 * period_ns                          # one interval of 3 periods: late
    steps = np.delete(np.arange(1002), [500, 501])         # the two steps of the gap lost
    f = ceiling.period_figures(stamps, steps, 1e-3)
    assert f['count'] == 1000 and f['lost'] == 2
    assert f['late_share'] == 1 / 999 and f['max_us'] == 2000.0 and f['p50_us'] == 0.0
    assert not ceiling.held(f, 1e-3)                       # 0.1 % late at most
    even = ceiling.period_figures(np.arange(0, 5000) * period_ns, np.arange(5000), 1e-3)
    assert even['late_share'] == 0.0 and ceiling.held(even, 1e-3)
    assert abs(even['rate_hz'] - 1000.0) < 1e-9
    assert ceiling.period_figures(stamps[:1], steps[:1], 1e-3)['rate_hz'] is None


def test_the_ceiling_section_measures_from_the_recording(tmp_path, capsys):
    from truss_bench.tools import bench
    out = tmp_path / 'results.json'
    assert bench.main(['--sections', 'ceiling', '--ceiling-rates', '1000',
                       '--ceiling-duration', '1.5', '--hogs', '0', '--out', str(out)]) == 0
    section = json.loads(out.read_text())['sections']['ceiling']
    assert list(section['conditions']) == ['quiet']                 # no hogs asked for
    run = section['conditions']['quiet']['runs'][0]
    assert run['exit_code'] == 0 and run['rate_hz'] == 1000.0
    states = run['state']['publish']
    assert 800 <= states['count'] <= 1100 and states['lost'] >= 0   # 1 s after the warm-up
    assert 900 < states['rate_hz'] < 1100 and run['command']['publish']['count'] > 150
    assert set(run['cpu_seconds']) == {'truss_plant', 'fuzzy_fl_controller', 'mcap_recorder'}
    assert 'ceiling quiet: ' in capsys.readouterr().out
