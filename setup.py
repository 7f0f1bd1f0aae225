from glob import glob

from setuptools import find_packages, setup

package_name = 'gear_rig_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='gear_rig_sim maintainers',
    maintainer_email='maintainers@gear-rig-sim.invalid',
    description='A virtual spur-gear test rig with optional one-way clutches, as ROS 2 nodes.',
    license='Apache-2.0',
    extras_require={'test': ['pytest']},
    # Keep this a literal dict: test/test_package.py reads it with ast.literal_eval.
    entry_points={
        'console_scripts': [
            'sim_node = gear_rig_sim.nodes.sim_node:main',
            'sweep_node = gear_rig_sim.nodes.sweep_node:main',
            'recorder_node = gear_rig_sim.nodes.recorder_node:main',
            'live_view = gear_rig_sim.nodes.live_view:main',
            'batch_sweep = gear_rig_sim.cli.batch_sweep:main',
            'replay = gear_rig_sim.cli.replay:main',
            'paper_study = gear_rig_sim.cli.paper_study:main',
            'demo = gear_rig_sim.cli.demo:main',
            'recover = gear_rig_sim.cli.recover:main',
            'continuation = gear_rig_sim.cli.continuation:main',
            'regime_map = gear_rig_sim.cli.regime_map:main',
        ],
    },
)
