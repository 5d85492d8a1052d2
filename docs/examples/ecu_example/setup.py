from setuptools import find_packages, setup

setup(
    name='ecu_example',
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/ecu_example']),
        ('share/ecu_example', ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    description='A tiny ECU that schedules injections ahead, tested against injector_sim.',
    license='Apache-2.0',
    entry_points={'console_scripts': ['ecu = ecu_example.ecu:main']},
)
