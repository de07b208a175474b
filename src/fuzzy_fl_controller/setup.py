import os
from glob import glob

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
    zip_safe=True,
    maintainer='truss-fuzzy-fl developers',
    maintainer_email='dev@truss-fuzzy-fl.invalid',
    description=('Fuzzy feedback-linearising controller for the truss plant '
                 '(pure-Python core plus rclpy node).'),
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'controller_node = fuzzy_fl_controller.controller_node:main',
            'recorder_node = fuzzy_fl_controller.recorder_node:main',
            'live_bridge = fuzzy_fl_controller.live_bridge:main',
            'simulate = fuzzy_fl_controller.tools.simulate:main',
            'compare = fuzzy_fl_controller.tools.compare:main',
            'run_experiment = fuzzy_fl_controller.tools.run_experiment:main',
            'demo = fuzzy_fl_controller.tools.demo:main',
            'replay = fuzzy_fl_controller.tools.replay:main',
            'recheck = fuzzy_fl_controller.tools.recheck:main',
            'analyze = fuzzy_fl_controller.tools.analyze:main',
            'info = fuzzy_fl_controller.tools.info:main',
            'recover = fuzzy_fl_controller.tools.recover:main',
            'sweep = fuzzy_fl_controller.tools.sweep:main',
            'bench = fuzzy_fl_controller.tools.bench:main',
            'check_plant = fuzzy_fl_controller.tools.check_plant:main',
        ],
    },
)
