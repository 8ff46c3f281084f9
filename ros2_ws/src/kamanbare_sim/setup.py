from setuptools import find_packages, setup

package_name = 'kamanbare_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'bench']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'README.md']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Kamanbare developers',
    maintainer_email='kamanbare@example.org',
    description='PyBullet stand-in for the Kamanbare robot hardware and the sim node',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim = kamanbare_sim.sim_node:main',
        ],
    },
)
