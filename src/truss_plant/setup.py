from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'truss_plant'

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
    description='Nondimensional truss plant simulator (pure-Python core plus rclpy node).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'plant_node = truss_plant.plant_node:main',
            'driver_node = truss_plant.driver_node:main',
            'truss_device = truss_plant.tools.truss_device:main',
            'check_plant = truss_plant.tools.check_plant:main',
        ],
    },
)
