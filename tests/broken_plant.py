"""A deliberately non-conforming lockstep plant, for tests/test_check_plant.py.

    python tests/broken_plant.py [--faults qos,stamp,force,skip,anystep] [--seconds-per-tau S]

It keeps the lockstep handshake (waits for a state subscriber and a command publisher,
requests a command every ``DECIMATION`` states, ignores commands with another step) on a
trivial model, with the step of config/paper.yaml, and breaks the contract as asked:

* ``qos``: the state publisher is best effort instead of reliable;
* ``stamp``: every stamp is 5 us later than tau * seconds_per_tau;
* ``force``: a command is applied one control interval late (the states after an answer
  carry the force of the answer before);
* ``skip``: the step index jumps by 2 once every 100 steps (tau stays step * h);
* ``anystep``: a command with any step index answers the pending request.
"""

import argparse
import math
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from truss_msgs.msg import ForceCommand, TrussState
from truss_runtime.contract import COMMAND, STATE

H = math.pi / (1000.0 * 0.5)        # config/paper.yaml: pi / (plant_rate_factor omega)
DECIMATION = 5                      # plant_rate_factor / control_rate_factor
FAULTS = ('qos', 'stamp', 'force', 'skip', 'anystep')
STAMP_OFFSET_NS = 5000


class BrokenPlant(Node):
    """Lockstep plant with the chosen contract violations."""

    def __init__(self, faults: set, seconds_per_tau: float):
        super().__init__('broken_plant')
        self.faults = faults
        self.seconds_per_tau = seconds_per_tau
        reliability = (ReliabilityPolicy.BEST_EFFORT if 'qos' in faults
                       else ReliabilityPolicy.RELIABLE)
        self.pub = self.create_publisher(
            TrussState, STATE.name,
            QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=reliability,
                       durability=DurabilityPolicy.VOLATILE))
        self.create_subscription(
            ForceCommand, COMMAND.name, self._on_command,
            QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE))
        self.step = 0
        self.x, self.x_dot = 0.3, 0.0
        self.applied = 0.0            # force over the last step
        self.previous_command = 0.0   # 'force' fault: applied one interval late
        self.waiting = None
        self.ready_ticks = 0
        self.gate = self.create_timer(0.01, self._wait_for_peers)

    def _wait_for_peers(self) -> None:
        ready = (self.pub.get_subscription_count() >= 1
                 and self.count_publishers(COMMAND.name) >= 1)
        self.ready_ticks = self.ready_ticks + 1 if ready else 0
        if self.ready_ticks >= 20:    # 0.2 s settle, as the simulated plant
            self.gate.cancel()
            self._publish(request=True)

    def _publish(self, request: bool) -> None:
        msg = TrussState()
        tau = self.step * H
        ns = int(round(tau * self.seconds_per_tau * 1e9))
        if 'stamp' in self.faults:
            ns += STAMP_OFFSET_NS
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.step = self.step
        msg.tau = tau
        msg.x, msg.x_dot = self.x, self.x_dot
        msg.force = self.applied
        msg.command_requested = request
        self.pub.publish(msg)
        if request:
            self.waiting = self.step

    def _on_command(self, msg: ForceCommand) -> None:
        if self.waiting is None or (msg.step != self.waiting and 'anystep' not in self.faults):
            return
        self.waiting = None
        force = msg.force
        if 'force' in self.faults:
            force, self.previous_command = self.previous_command, msg.force
        for i in range(DECIMATION):
            # a damped oscillator, explicit Euler: the numbers do not matter here
            self.x, self.x_dot = (self.x + H * self.x_dot,
                                  self.x_dot + H * (-self.x - 0.05 * self.x_dot + force))
            self.applied = force
            skip = 'skip' in self.faults and self.step % 100 == 50
            self.step += 2 if skip else 1
            self._publish(request=(i == DECIMATION - 1))


def parse_faults(text: str) -> set:
    """Comma-separated fault names, validated."""
    faults = {f for f in text.split(',') if f}
    unknown = sorted(faults - set(FAULTS))
    if unknown:
        raise argparse.ArgumentTypeError(f"unknown fault '{unknown[0]}'; known: "
                                         + ', '.join(FAULTS))
    return faults


def main(argv=None) -> int:
    """Run until SIGINT/SIGTERM."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--faults', type=parse_faults, default={'qos', 'stamp', 'force'},
                        help='comma-separated: ' + ', '.join(FAULTS) + ' (default: qos, stamp, '
                        'force)')
    parser.add_argument('--seconds-per-tau', type=float, default=1.0)
    args = parser.parse_args(argv)
    rclpy.init()
    node = BrokenPlant(args.faults, args.seconds_per_tau)
    try:
        while rclpy.ok():          # ends also when SIGTERM came before the spin began
            rclpy.spin_once(node, timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
