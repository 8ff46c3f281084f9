from setuptools import find_packages, setup

package_name = 'kamanbare_description'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'README.md']),
        ('share/' + package_name + '/urdf', ['urdf/kamanbare.urdf']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Kamanbare developers',
    maintainer_email='kamanbare@example.org',
    description='Kamanbare robot description: URDF, names, kinematics and the state publisher',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'state_publisher = kamanbare_description.state_publisher:main',
        ],
    },
)
