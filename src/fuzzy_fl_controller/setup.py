from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'fuzzy_fl_controller'

data_files = [
    ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
    ('share/' + package_name, ['package.xml']),
]
# Optional launch/ and config/ directories are installed when present.
for subdir in ('launch', 'config'):
    files = sorted(f for f in glob(os.path.join(subdir, '*')) if os.path.isfile(f))
    if files:
        data_files.append((os.path.join('share', package_name, subdir), files))

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=data_files,
    install_requires=['setuptools'],
    tests_require=['pytest'],
    zip_safe=True,
    maintainer='truss-fuzzy-fl developers',
    maintainer_email='dev@truss-fuzzy-fl.invalid',
    description=('Fuzzy feedback-linearising controller for the truss plant '
                 '(pure-Python core plus rclpy node).'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = fuzzy_fl_controller.controller_node:main',
            # moved to packages of their own; these names run them from there
            'recorder_node = fuzzy_fl_controller.moved:recorder_node',
            'live_bridge = fuzzy_fl_controller.moved:live_bridge',
            'simulate = fuzzy_fl_controller.moved:simulate',
            'compare = fuzzy_fl_controller.moved:compare',
            'run_experiment = fuzzy_fl_controller.moved:run_experiment',
            'demo = fuzzy_fl_controller.moved:demo',
            'replay = fuzzy_fl_controller.moved:replay',
            'recheck = fuzzy_fl_controller.moved:recheck',
            'analyze = fuzzy_fl_controller.moved:analyze',
            'info = fuzzy_fl_controller.moved:info',
            'recover = fuzzy_fl_controller.moved:recover',
            'sweep = fuzzy_fl_controller.moved:sweep',
            'bench = fuzzy_fl_controller.moved:bench',
            'check_plant = fuzzy_fl_controller.moved:check_plant',
        ],
    },
)
