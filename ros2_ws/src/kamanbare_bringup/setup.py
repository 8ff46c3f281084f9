from setuptools import find_packages, setup

package_name = 'kamanbare_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['config/graph.yaml', 'config/foxglove_layout.json']),
        ('share/' + package_name + '/launch', ['launch/kamanbare.launch.py']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Kamanbare developers',
    maintainer_email='kamanbare@example.org',
    description='Bring-up of the Kamanbare node graph: graph description, launch file, composed mode, Foxglove bridge',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'composed = kamanbare_bringup.composed:main',
            'kamanbare-composed = kamanbare_bringup.composed:main',
            'foxglove_bridge = kamanbare_bringup.foxglove_bridge:main',
        ],
    },
)
