"""The layers of fuzzy_fl_controller: the numerical core and the offline library imports no
rclpy (README, Layout)."""

import subprocess
import sys

# The core, and the library of the offline tools (scripts/analyze, scripts/sweep,
# scripts/recheck, scripts/info), which read files and compute without a ROS graph.
RCLPY_FREE = ('fuzzy_fl_controller.fuzzy', 'fuzzy_fl_controller.control_law',
              'fuzzy_fl_controller.safety', 'fuzzy_fl_controller.closed_loop',
              'fuzzy_fl_controller.metrics', 'fuzzy_fl_controller.batch',
              'fuzzy_fl_controller.analysis', 'fuzzy_fl_controller.sweeps',
              'fuzzy_fl_controller.log_recheck', 'fuzzy_fl_controller.mcap_info')


def test_the_core_and_the_offline_library_import_no_rclpy():
    code = ('import sys\n' + ''.join(f'import {m}\n' for m in RCLPY_FREE)
            + "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == '[]'
