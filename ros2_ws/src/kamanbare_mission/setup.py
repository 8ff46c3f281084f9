import glob

from setuptools import find_packages, setup

package_name = 'kamanbare_mission'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    package_data={package_name: ['web/*.html', 'web/*.js', 'web/*.css']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'PROTOCOL.md', 'README.md']),
        # missions as data (the graph description's scenarios name them)
        ('share/' + package_name + '/missions', sorted(glob.glob('missions/*.yaml'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Kamanbare developers',
    maintainer_email='kamanbare@example.org',
    description='Mission Control, Communication and Environmental Inspection of the Kamanbare robot',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'mission_control = kamanbare_mission.mission_control_node:main',
            'communication = kamanbare_mission.communication_node:main',
            'environmental_inspection = kamanbare_mission.inspection_node:main',
            'web_station = kamanbare_mission.web_station_node:main',
        ],
    },
)
