from setuptools import find_packages, setup

package_name = 'kamanbare_common'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'README.md']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Kamanbare developers',
    maintainer_email='kamanbare@example.org',
    description='Kamanbare node helpers: main, parameters, diagnostics, QoS profiles, stamps',
    license='Apache-2.0',
)
