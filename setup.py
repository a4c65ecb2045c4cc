"""ament_python build of lsn_ros (works with colcon, pip and pip -e)."""
from glob import glob
import os

from setuptools import setup

PACKAGE = 'lsn_ros'


def _model_files():
    return sorted(f for f in glob('models/*') if os.path.isfile(f))


setup(
    name=PACKAGE,
    version='0.1.0',
    packages=[
        'lsn_ros', 'lsn_ros.snn', 'lsn_ros.data', 'lsn_ros.nodes', 'lsn_ros.bench',
        'msg_adapters',
    ],
    # the C source of the native neuron loops, compiled on first use (lsn_ros/snn/native.py)
    package_data={'lsn_ros.snn': ['_kernels.c']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/models', _model_files()),
    ],
    install_requires=['setuptools'],
    extras_require={'test': ['pytest']},
    zip_safe=False,
    maintainer='lsn_ros maintainers',
    maintainer_email='lsn-ros@example.com',
    description='Location spiking neurons for event-driven tactile perception in ROS 2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'lsn-ros = lsn_ros.cli:main',
            'classifier = lsn_ros.nodes.classifier:main',
            'slip_detector = lsn_ros.nodes.slip_detector:main',
            'replay = lsn_ros.nodes.replay:main',
        ],
    },
)
