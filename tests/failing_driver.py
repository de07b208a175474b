"""A driver_node whose adapter fails, for tests/test_fault_path.py.

    python tests/failing_driver.py --fail-after N --io-log PATH [--fail-in read|write|open]
                                   --ros-args ...

The node is the project's ``driver_node`` (:class:`truss_plant.plant_node.TrussPlantNode`
with the driver's parameters) around :class:`FailingTruss`: the simulated hardware adapter
whose ``read`` (or ``write``, or ``open``) raises ``OSError`` once it has been called N
times, as a sensor bus that stops answering (or a device that cannot be reached). Every
``write``, the failure, ``open`` and ``close`` are logged to PATH, one line each
(``write <force>``, ``fail <wall time>``, ``open``, ``close``), so the test sees which force
the actuator was left with.
"""

import argparse
import sys
import time

from truss_plant.core.model import PLANT_PARAMS, PlantConfig
from truss_plant.hardware.adapter import ADAPTER_PARAMS, Imperfections, SimulatedTruss
from truss_plant.plant_node import TrussPlantNode
from truss_runtime.params import pick
from truss_runtime.spin import spin_node


class FailingTruss(SimulatedTruss):
    """SimulatedTruss whose ``fail_in`` method raises OSError after ``fail_after`` calls."""

    def __init__(self, params: dict, fail_after: int, fail_in: str, io_log):
        super().__init__(PlantConfig.from_dict(pick(PLANT_PARAMS, params)),
                         Imperfections.from_dict(pick(ADAPTER_PARAMS, params)))
        self.fail_after = fail_after
        self.fail_in = fail_in
        self.calls = 0
        self.failed = False
        self.io_log = io_log

    def _log(self, line: str) -> None:
        self.io_log.write(line + '\n')
        self.io_log.flush()

    def _maybe_fail(self, method: str) -> None:
        if method != self.fail_in:
            return
        self.calls += 1
        if self.calls > self.fail_after:
            if not self.failed:
                self.failed = True
                self._log(f'fail {time.time():.6f}')
            raise OSError(f'sensor bus: no answer ({method} {self.calls}, test adapter)')

    def open(self) -> None:
        self._maybe_fail('open')
        self._log('open')

    def read(self):
        self._maybe_fail('read')
        return super().read()

    def write(self, force: float) -> None:
        self._maybe_fail('write')
        self._log(f'write {force!r}')
        super().write(force)

    def close(self) -> None:
        self._log('close')
        SimulatedTruss.write(self, 0.0)      # zero force, whatever fails


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--fail-after', type=int, required=True)
    parser.add_argument('--fail-in', choices=('read', 'write', 'open'), default='read')
    parser.add_argument('--io-log', required=True)
    args = parser.parse_args(argv[1:split])
    io_log = open(args.io_log, 'w', encoding='utf-8')

    def make_node():
        return TrussPlantNode(lambda p: FailingTruss(p, args.fail_after, args.fail_in, io_log),
                              ADAPTER_PARAMS)
    try:
        return spin_node(make_node, 'truss_plant', [argv[0]] + argv[split:])
    finally:
        io_log.close()


if __name__ == '__main__':
    sys.exit(main())
