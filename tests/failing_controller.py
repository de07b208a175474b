"""A controller_node whose control law fails, for tests/test_fault_path.py.

    python tests/failing_controller.py --fail-after N --io-log PATH --ros-args ...

The node is the project's ``controller_node``
(:class:`fuzzy_fl_controller.controller_node.FuzzyFLControllerNode`, the same parameters,
both time modes) around :class:`FailingLaw`: the control law of the parameters
(:class:`~fuzzy_fl_controller.core.controller.Controller`) whose ``compute``
raises ``ZeroDivisionError`` once it has been called N times, as a bug in a control law
would. Every force it computed and the failure go to PATH, one line each
(``compute <force>``, ``fail <wall time>``), so the test knows when the fault happened.
"""

import argparse
import sys
import time

from fuzzy_fl_controller.controller_node import FuzzyFLControllerNode
from fuzzy_fl_controller.core.controller import Controller, controller_params
from fuzzy_fl_controller.core.safety import SafeController
from truss_runtime.params import pick
from truss_runtime.spin import spin_node


class FailingLaw(Controller):
    """The control law whose ``compute`` raises ZeroDivisionError after ``fail_after`` calls."""

    def __init__(self, config, fail_after: int, io_log):
        super().__init__(config)
        self.fail_after = fail_after
        self.calls = 0
        self.io_log = io_log

    def _log(self, line: str) -> None:
        self.io_log.write(line + '\n')
        self.io_log.flush()

    def compute(self, x: float, x_dot: float):
        self.calls += 1
        if self.calls > self.fail_after:
            if self.calls == self.fail_after + 1:
                self._log(f'fail {time.time():.6f}')
            raise ZeroDivisionError(f'control law: division by zero (sample {self.calls}, '
                                    'test law)')
        out = super().compute(x, x_dot)
        self._log(f'compute {out.force!r}')
        return out


class FailingControllerNode(FuzzyFLControllerNode):
    """controller_node with :class:`FailingLaw` as its control law (built at configure)."""

    def __init__(self, fail_after: int, io_log):
        self.fail_after = fail_after
        self.io_log = io_log
        super().__init__()

    def configure(self, p: dict) -> None:
        super().configure(p)
        law = FailingLaw(Controller.from_dict(
            pick(controller_params(), p)).config, self.fail_after, self.io_log)
        self.controller = law
        self.safe = SafeController(law, p['state_bounds'])


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else argv)
    split = argv.index('--ros-args') if '--ros-args' in argv else len(argv)
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--fail-after', type=int, required=True)
    parser.add_argument('--io-log', required=True)
    args = parser.parse_args(argv[1:split])
    io_log = open(args.io_log, 'w', encoding='utf-8')
    try:
        return spin_node(lambda: FailingControllerNode(args.fail_after, io_log),
                         'fuzzy_fl_controller', [argv[0]] + argv[split:])
    finally:
        io_log.close()


if __name__ == '__main__':
    sys.exit(main())
