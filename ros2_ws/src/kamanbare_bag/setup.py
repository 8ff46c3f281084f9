from setuptools import find_packages, setup

package_name = 'kamanbare_bag'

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
    description='kamanbare-bag: rosbag2-compatible MCAP recording, replay, info and reindex without rosbag2',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'kamanbare-bag = kamanbare_bag.cli:main',
            'record = kamanbare_bag.cli:record_main',
            'play = kamanbare_bag.cli:play_main',
            'info = kamanbare_bag.cli:info_main',
            'reindex = kamanbare_bag.cli:reindex_main',
        ],
    },
)
