from glob import glob

from setuptools import find_packages, setup

package_name = 'ev_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob('config/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='ev-drivetrain team',
    maintainer_email='dev@ev-drivetrain.invalid',
    description='Starts the ev-drivetrain graph without ros2 launch, and the ev command (split, cycle, sweep, run, node, ...).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'ev = ev_bringup.cli:main',
            'bag_recorder = ev_bringup.recorder:main',
        ],
    },
)
