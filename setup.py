"""ament_python build of lsn_ros (works with colcon, pip and pip -e)."""
from glob import glob
import os
import sys

from setuptools import setup

PACKAGE = 'lsn_ros'

# The one command for users: `lsn-ros` (`lsn-ros run <node>` starts a node).
CLI_SCRIPTS = ['lsn-ros = lsn_ros.cli:main']
# The node executables `ros2 run lsn_ros <node>` looks for in <prefix>/lib/lsn_ros/.
NODE_SCRIPTS = [
    'classifier = lsn_ros.nodes.classifier:main',
    'slip_detector = lsn_ros.nodes.slip_detector:main',
    'perception = lsn_ros.nodes.perception:main',
    'managed_classifier = lsn_ros.nodes.managed:main_managed_classifier',
    'managed_slip_detector = lsn_ros.nodes.managed:main_managed_slip_detector',
    'replay = lsn_ros.nodes.replay:main',
]
# pip builds a wheel (PEP 517 `bdist_wheel`, PEP 660 `editable_wheel`, metadata via
# `dist_info`) whose console scripts land in the user's bin/ on PATH: there generic names
# like `replay` or `classifier` would shadow other tools, so a pip install gets only
# `lsn-ros`. colcon (ament_python) runs `setup.py egg_info / build / install / develop`
# with setup.cfg sending the scripts to lib/lsn_ros/ (not on PATH): it gets the node
# executables too.
PIP_BUILD = any(cmd in sys.argv for cmd in ('bdist_wheel', 'editable_wheel', 'dist_info'))


def _files(pattern):
    return sorted(f for f in glob(pattern) if os.path.isfile(f))


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[
        'lsn_ros', 'lsn_ros.checkpoint', 'lsn_ros.snn', 'lsn_ros.data', 'lsn_ros.nodes',
        'lsn_ros.bench', 'msg_adapters',
    ],
    # the C source of the native neuron loops, compiled on first use (lsn_ros/snn/native.py)
    package_data={'lsn_ros.snn': ['_kernels.c', '_kernels_body.h']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml', 'LICENSE']),
        ('share/' + PACKAGE + '/models', _files('models/*')),
        # ROS params files and the launch file (share/lsn_ros/config, .../launch)
        ('share/' + PACKAGE + '/config', _files('config/*.yaml')),
        ('share/' + PACKAGE + '/launch', _files('launch/*.launch.py')),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='lsn_ros maintainers',
    maintainer_email='lsn-ros@example.com',
    description='Location spiking neurons for event-driven tactile perception in ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': CLI_SCRIPTS + ([] if PIP_BUILD else NODE_SCRIPTS),
    },
)
