from glob import glob

from setuptools import find_packages, setup

package_name = 'kamanbare_tuning'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Kamanbare developers',
    maintainer_email='kamanbare@example.org',
    description='CPG parameter optimisation, climbing-parameter optimisation and offline scenario sweeps',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'kamanbare-tune = kamanbare_tuning.cli:main',
            'kamanbare-sweep = kamanbare_tuning.sweep:main',
        ],
    },
)
