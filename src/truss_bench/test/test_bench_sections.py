"""The bench's offline sections and its solve_ivp peer."""

import json

import numpy as np
import pytest

from fuzzy_fl_controller.core.closed_loop import simulate
from fuzzy_fl_controller.core.control_law import ControllerConfig, FuzzyFeedbackLinearization
from truss_plant.core.model import PlantConfig

PLANT = PlantConfig.from_dict({})
CONTROLLER = ControllerConfig.from_dict({})


def test_solve_ivp_peer_holds_the_force_per_interval_like_the_core():
    pytest.importorskip('scipy')
    from truss_bench.bench import ivp_closed_loop
    ref = simulate(PLANT, FuzzyFeedbackLinearization(CONTROLLER), 1)
    x, v, force, nfev = ivp_closed_loop(PLANT, FuzzyFeedbackLinearization(CONTROLLER), 1,
                                        'DOP853', 1e-12, 1e-14)
    assert nfev > 0
    held = force[1:1 + 5 * ((len(force) - 1) // 5)].reshape(-1, 5)   # u held per interval
    assert force[0] == 0.0 and np.all(held == held[:, :1])
    np.testing.assert_allclose(force, ref.force, rtol=0, atol=1e-9)
    np.testing.assert_allclose(x, ref.x, rtol=0, atol=1e-11)
    np.testing.assert_allclose(v, ref.x_dot, rtol=0, atol=1e-11)


def test_bench_writes_sections_and_machine_state(tmp_path, capsys):
    from truss_bench import bench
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
    assert 'runs/s' in printed and 'C reference peer' in printed
    assert core['jit']['cold_seconds'] > 0
    sweep_section = doc['sections']['sweep']
    assert sweep_section['ratio_dask_to_best_in_process'] > 0
    assert sweep_section['seconds_10k_40'] > 0 and sweep_section['scenarios'] == 20
    assert set(doc['sections']) == {'lockstep', 'core', 'sweep'}    # only what was asked
