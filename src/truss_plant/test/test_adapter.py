"""The adapter boundary and the watchdog (pure Python, no ROS)."""

import math

import pytest

from truss_plant.core.integrator import TrussSimulator
from truss_plant.core.model import PlantConfig
from truss_plant.hardware.adapter import Imperfections, SimulatedTruss, TrussAdapter, quantize
from truss_runtime.params import ParameterError
from truss_runtime.watchdog import Watchdog

CONFIG = PlantConfig.from_dict({})


def _drive(adapter: TrussAdapter, forces):
    """Read, write, read, ... as the plant node does, and return the measurements."""
    samples = [adapter.read()]
    for u in forces:
        adapter.write(u)
        samples.append(adapter.read())
    return samples


def test_ideal_adapter_is_the_core_simulator_bit_for_bit():
    forces = [0.3 * math.sin(0.01 * k) for k in range(2000)]
    samples = _drive(SimulatedTruss(CONFIG), forces)
    sim = TrussSimulator(CONFIG)
    for k, u in enumerate(forces):
        assert (samples[k].x, samples[k].x_dot) == (sim.x, sim.x_dot)
        sim.apply_force(u)
        sim.step()
    assert (samples[-1].x, samples[-1].x_dot, samples[-1].force) == (sim.x, sim.x_dot, forces[-1])


def test_sensor_noise_has_the_configured_spread_and_repeats_with_the_seed():
    imp = Imperfections.from_dict({'sensor_noise': [0.01, 0.02], 'noise_seed': 7})
    noisy = _drive(SimulatedTruss(CONFIG, imp), [0.0] * 4000)
    exact = _drive(SimulatedTruss(CONFIG), [0.0] * 4000)
    dx = [n.x - e.x for n, e in zip(noisy, exact)]
    dv = [n.x_dot - e.x_dot for n, e in zip(noisy, exact)]
    for d, sigma in ((dx, 0.01), (dv, 0.02)):
        mean = sum(d) / len(d)
        std = math.sqrt(sum((v - mean) ** 2 for v in d) / len(d))
        assert abs(mean) < 4 * sigma / math.sqrt(len(d))
        assert std == pytest.approx(sigma, rel=0.05)
    again = _drive(SimulatedTruss(CONFIG, imp), [0.0] * 4000)
    assert [s.x for s in again] == [s.x for s in noisy]


def test_quantization_rounds_readings_to_the_resolution():
    imp = Imperfections.from_dict({'sensor_resolution': [1e-3, 1e-2]})
    for s in _drive(SimulatedTruss(CONFIG, imp), [0.0] * 500):
        assert s.x / 1e-3 == pytest.approx(round(s.x / 1e-3), abs=1e-6)
        assert s.x_dot / 1e-2 == pytest.approx(round(s.x_dot / 1e-2), abs=1e-6)
    assert quantize(0.1234, 0.0) == 0.1234


def test_measurement_latency_shows_the_state_some_steps_old():
    imp = Imperfections.from_dict({'sensor_delay_steps': 3})
    delayed = _drive(SimulatedTruss(CONFIG, imp), [0.01] * 100)
    exact = _drive(SimulatedTruss(CONFIG), [0.01] * 100)
    assert [s.x for s in delayed[3:]] == [s.x for s in exact[:-3]]
    assert delayed[0].x == delayed[3].x == exact[0].x


def test_actuator_saturates_and_lags():
    imp = Imperfections.from_dict({'actuator_limit': 0.5, 'actuator_time_constant': 0.1})
    adapter = SimulatedTruss(CONFIG, imp)
    h = adapter.step_size
    applied = [s.force for s in _drive(adapter, [2.0] * 2000)]
    # first-order step response towards the saturated command 0.5
    for k in (1, 10, 100, 1000):
        assert applied[k] == pytest.approx(0.5 * (1 - math.exp(-k * h / 0.1)), rel=1e-9)
    assert max(applied) <= 0.5


def test_invalid_adapter_parameters_are_named():
    with pytest.raises(ParameterError, match='sensor_noise'):
        Imperfections.from_dict({'sensor_noise': [-0.1, 0.0]})
    with pytest.raises(ParameterError, match='sensor_delay_steps'):
        Imperfections.from_dict({'sensor_delay_steps': -1})


def test_watchdog_counts_each_outage_once():
    w = Watchdog(0.5)
    assert w.expired(0.0) and w.lapses == 0          # nothing received yet
    assert not w.feed(1.0)                            # the first input is no recovery
    assert not w.expired(1.4)
    assert w.expired(1.6) and w.expired(3.0) and w.lapses == 1
    assert w.feed(3.1) and w.recoveries == 1
    assert not w.expired(3.5)
    with pytest.raises(ValueError):
        Watchdog(0.0)


def test_the_rig_side_and_the_core_import_no_rclpy():
    """truss_device runs as firmware would, without ROS; the numerical core is rclpy-free."""
    import subprocess
    import sys
    modules = ('truss_plant.core.model', 'truss_plant.core.integrator', 'truss_plant.core.batch',
               'truss_plant.core.chaos', 'truss_plant.hardware.adapter', 'truss_runtime.watchdog',
               'truss_plant.hardware.protocol', 'truss_plant.hardware.udp',
               'truss_runtime.scheduling', 'truss_plant.hardware.device',
               'truss_plant.tools.truss_device')
    code = ('import sys\n' + ''.join(f'import {m}\n' for m in modules)
            + "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == '[]'
