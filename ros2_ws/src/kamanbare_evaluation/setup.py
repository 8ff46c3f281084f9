from setuptools import find_packages, setup

package_name = 'kamanbare_evaluation'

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
    description='Runs of the Kamanbare graph and their evaluation: runner, mission driver, offline loop, '
                'run metrics, report, figures, scenario matrix',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'kamanbare-run = kamanbare_evaluation.runner:main',
            'report = kamanbare_evaluation.report:main',
            'matrix = kamanbare_evaluation.matrix:main',
        ],
    },
)
