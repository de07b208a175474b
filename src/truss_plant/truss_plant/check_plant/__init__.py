"""The plant checker: conformance of the plant side of the controller/plant contract.

``scripts/check_plant`` is the command.

Checks whatever node publishes the state topic of the check's namespace right now (the
simulated plant or a hardware driver; ``/truss/state`` in the default namespace,
``/rig_a/truss/state`` with ``--ros-args -r __ns:=/rig_a``) against the topic contract of the
README. The check stands in for the controller: it subscribes to the states and publishes
ForceCommands, so NO CONTROLLER MAY RUN AT THE SAME TIME (the check refuses to start when
another node publishes the namespace's ``truss/force_command``). The timing (omega,
plant_rate_factor, control_rate_factor, seconds_per_tau, lockstep_timeout) is read from the
plant's parameter file; the time mode is decided once, from the states (``--mode auto``) or
by ``--mode``, and every clause uses it. Clauses:

1. topic types: ``truss/state`` has exactly the type truss_msgs/msg/TrussState and >= 1
   publisher; ``truss/force_command`` has a truss_msgs/msg/ForceCommand subscriber.
2. qos: the state publisher is reliable and volatile; the command subscriber reliable.
3. rate: realtime: the measured state rate is within 2 % of 1/(h seconds_per_tau);
   lockstep: every answered request is followed by exactly ``decimation`` states.
4. jitter (realtime): p99 of |inter-arrival - period| below the bound (``--max-jitter-us``,
   default half a period); not applicable in lockstep.
5. monotonic: steps increase by exactly 1, stamps strictly increase, tau == step h
   (1e-9 relative), and the stamp follows the time base (docs/interface.md) of the observed
   time mode: lockstep stamp == tau seconds_per_tau (1 us); realtime the plant's node
   clock at publication: wall time (within 20 ms of the writer's source timestamp) or, for
   a plant on simulation time (use_sim_time, its own /clock), tau seconds_per_tau (1 us),
   told by the first state.
6. command response: the check commands 0.01 for the first half of the window and 0.02 for
   the second; lockstep: the ``force`` of the states after each answer equals the commanded
   force exactly; realtime: it shows (|force - commanded| < 1e-9) within 3 control periods
   and stays. Realtime: the check commands 0 when it ends.
7. handshake: lockstep: each answered request leads to the next request exactly
   ``decimation`` steps later; commands with a wrong step index (sent mid-run, well within
   lockstep_timeout) do not advance the plant, the correct answer then does. Realtime:
   command_requested is never set.

The layers: :mod:`.observe` (the timing, the :class:`~.observe.PlantChecker` node and what
it observed), :mod:`.clauses` (the verdicts), :mod:`.report` (text and JSON), :mod:`.run`
(:func:`~.run.run_check` in a context of its own, :func:`~.run.check_and_report` for the
command).
"""

from truss_plant.check_plant.clauses import (
                                             Clause,
                                             clause_handshake,
                                             clause_jitter,
                                             clause_monotonic,
                                             clause_qos,
                                             clause_rate,
                                             clause_response,
                                             clause_types,
                                             stamp_basis,
)
from truss_plant.check_plant.observe import FORCES, Observation, PlantChecker, Timing, load_timing
from truss_plant.check_plant.report import format_report, json_report
from truss_plant.check_plant.run import UsageError, check_and_report, run_check

__all__ = ['FORCES', 'Clause', 'Observation', 'PlantChecker', 'Timing', 'UsageError',
           'check_and_report', 'clause_handshake', 'clause_jitter', 'clause_monotonic',
           'clause_qos', 'clause_rate', 'clause_response', 'clause_types', 'format_report',
           'json_report', 'load_timing', 'run_check', 'stamp_basis']
