"""ament_python build script for injector_sim. Build with colcon (see README), not pip."""

import os
import sys
from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'injector_sim'
# Written here as well as in injector_sim/resources.py (the runtime's home): a build script must
# not import the package it builds (its dependencies need not be installed yet).

# A wheel (``pip install .`` / ``pip install -e .``) would put console scripts called ``node``,
# ``record``, ... on PATH, shadowing Node.js. The documented builds use colcon, which installs
# them under lib/injector_sim/ instead (see setup.cfg). Refuse the wheel paths.
_WHEEL_COMMANDS = {'bdist_wheel', 'editable_wheel'}
if _WHEEL_COMMANDS.intersection(sys.argv[1:]) and not os.environ.get('INJECTOR_SIM_ALLOW_WHEEL'):
    sys.exit(
        'injector_sim: building a wheel (pip install) would put an executable named "node" on '
        'PATH. Build with colcon instead: bash scripts/bootstrap.sh (see README). '
        'Set INJECTOR_SIM_ALLOW_WHEEL=1 to override.'
    )

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', sorted(glob('config/*.yaml') + glob('config/*.xml'))),
        ('share/' + PACKAGE + '/launch', sorted(glob('launch/*.launch.py'))),
        ('share/' + PACKAGE + '/config/examples', sorted(glob('config/examples/*'))),
        ('share/' + PACKAGE + '/doc', sorted(glob('docs/*.md') + glob('docs/*.png'))),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='injector_sim developers',
    maintainer_email='injector-sim@example.com',
    description='Virtual low-pressure gas injector served as a ROS 2 node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'node = injector_sim.ros.node:main',
            'record = injector_sim.ros.recorder:main',
            'ecu_demo = injector_sim.ros.ecu_node:main',
            'warm_up = injector_sim.warm_up:main',
        ],
    },
)
