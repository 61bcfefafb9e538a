"""ament_python package fts_aerial (also installable with pip into a virtual environment)."""

import os

from setuptools import find_packages, setup

package_name = 'fts_aerial'


def share_tree(folder, suffix):
    """data_files for every ``*suffix`` file under ``folder``, subfolders kept, into share/."""
    entries = []
    for root, dirs, files in os.walk(folder):
        dirs.sort()
        wanted = sorted(os.path.join(root, f) for f in files if f.endswith(suffix))
        if wanted:
            entries.append((os.path.join('share', package_name, root), wanted))
    return entries


setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['fts_aerial', 'fts_aerial.*', 'msg_adapters',
                                    'msg_adapters.*']),
    package_data={'fts_aerial': ['py.typed'],
                  # the ground station's page and its vendored scripts, with their licences
                  'fts_aerial.station': ['web/*.html', 'web/*.js', 'web/*.css',
                                         'web/vendor/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'LICENSE']),
        *share_tree('params', '.yaml'),
    ],
    install_requires=['setuptools'],
    zip_safe=False,  # the station serves its page from the package's folder
    maintainer='fts_aerial maintainers',
    maintainer_email='maintainers@fts-aerial.invalid',
    description='Fault-tolerant control of a quadrotor with a cable-suspended payload and '
                'blade damage (FTDO, enhanced coupling, geometric SO(3) control).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fts-sim = fts_aerial.sim.cli:main',
            'fts-analyze = fts_aerial.analysis.cli:main',
            'fts-bringup = fts_aerial.bringup:main',
            'fts-campaign = fts_aerial.campaign.cli:main',
            'fts-bag = fts_aerial.bag.cli:main',
            'fts-preflight = fts_aerial.preflight:main',
            'fts-goal = fts_aerial.nodes.goal:main',
            'fts-flight = fts_aerial.flight_cli:main',
            'estimator = fts_aerial.nodes.estimator:main',
            'controller = fts_aerial.nodes.controller:main',
            'plant = fts_aerial.nodes.plant:main',
            'recorder = fts_aerial.nodes.recorder:main',
            'replay = fts_aerial.nodes.replay:main',
            'mavlink_bridge = fts_aerial.nodes.mavlink_bridge:main',
            'viz = fts_aerial.nodes.viz:main',
            'fts-station = fts_aerial.station.server:main',
        ],
    },
)
