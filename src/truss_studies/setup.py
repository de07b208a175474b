from glob import glob
import os

from setuptools import find_packages, setup

package_name = 'truss_studies'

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
    description=('Offline studies and analysis of the truss loop: simulate, compare, sweeps '
                 'and the comparison of the control laws on Dask, analysis and recheck of '
                 'recorded runs.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'simulate = truss_studies.tools.simulate:main',
            'compare = truss_studies.tools.compare:main',
            'analyze = truss_studies.tools.analyze:main',
            'recheck = truss_studies.tools.recheck:main',
            'sweep = truss_studies.tools.sweep:main',
            'compare_laws = truss_studies.tools.compare_laws:main',
        ],
    },
)
