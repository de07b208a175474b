"""The pure layers import no rclpy.

The numerical cores, the hardware side and the offline library run without a ROS graph
(docs/architecture.md).
"""

import subprocess
import sys

RCLPY_FREE = (
    'truss_runtime.params', 'truss_runtime.param_files', 'truss_runtime.timing',
    'truss_runtime.watchdog', 'truss_runtime.scheduling', 'truss_runtime.errors',
    'truss_runtime.signals', 'truss_runtime.status',
    'truss_plant.core.model', 'truss_plant.core.integrator', 'truss_plant.core.batch',
    'truss_plant.core.chaos', 'truss_plant.hardware.adapter', 'truss_plant.hardware.udp',
    'truss_plant.hardware.protocol', 'truss_plant.hardware.device',
    'truss_plant.tools.truss_device', 'truss_plant.parameters',
    'fuzzy_fl_controller.core.fuzzy', 'fuzzy_fl_controller.core.control_law',
    'fuzzy_fl_controller.core.safety', 'fuzzy_fl_controller.core.closed_loop',
    'fuzzy_fl_controller.core.metrics', 'fuzzy_fl_controller.core.batch',
    'fuzzy_fl_controller.parameters',
    'truss_recording.info', 'truss_recording.reader',
    'truss_studies.analyze', 'truss_studies.sweep', 'truss_studies.recheck',
    'truss_studies.scenario',
)


def test_the_cores_the_hardware_side_and_the_offline_library_import_no_rclpy():
    code = ('import sys\n' + ''.join(f'import {m}\n' for m in RCLPY_FREE)
            + "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == '[]'


def test_the_check_fails_for_a_module_that_imports_rclpy():
    code = ('import sys\nimport truss_runtime.spin\n'
            "print(sorted(m for m in sys.modules if m.split('.')[0] == 'rclpy'))")
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() != '[]'
