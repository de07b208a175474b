"""Executables that moved from this package to packages of their own.

``ros2 run fuzzy_fl_controller recorder_node`` (and the others below) keeps working: each name
here replaces its process with the executable of the same name in its new home, found through
the ament index as ``ros2 run`` finds it, with the same arguments.
"""

from truss_runtime.processes import exec_moved

NEW_HOMES = {
    'recorder_node': 'truss_recording', 'info': 'truss_recording',
    'recover': 'truss_recording', 'replay': 'truss_recording',
    'live_bridge': 'truss_live',
    'simulate': 'truss_studies', 'compare': 'truss_studies', 'analyze': 'truss_studies',
    'recheck': 'truss_studies', 'sweep': 'truss_studies',
    'bench': 'truss_bench',
    'run_experiment': 'truss_bringup', 'demo': 'truss_bringup',
    'check_plant': 'truss_plant',
}


def _alias(executable: str):
    def run() -> int:
        return exec_moved(NEW_HOMES[executable], executable)
    run.__name__ = executable
    run.__doc__ = f'``{executable}``, now in ``{NEW_HOMES[executable]}``.'
    return run


recorder_node = _alias('recorder_node')
info = _alias('info')
recover = _alias('recover')
replay = _alias('replay')
live_bridge = _alias('live_bridge')
simulate = _alias('simulate')
compare = _alias('compare')
analyze = _alias('analyze')
recheck = _alias('recheck')
sweep = _alias('sweep')
bench = _alias('bench')
run_experiment = _alias('run_experiment')
demo = _alias('demo')
check_plant = _alias('check_plant')
