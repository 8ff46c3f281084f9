from glob import glob

from setuptools import find_packages, setup

package_name = 'kamanbare_actuators'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Kamanbare developers',
    maintainer_email='kamanbare@example.org',
    description='Actuators Control (motor boards) of the Kamanbare robot',
    license='Apache-2.0',
    entry_points={'console_scripts': ['actuators_control = kamanbare_actuators.actuators_node:main']},
)
