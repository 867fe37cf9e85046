# Copyright 2026 compliance_planner maintainers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

from glob import glob

from setuptools import find_packages, setup

package_name = 'compliance_planner'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + package_name + '/config/examples', glob('config/examples/*.yaml')),
        ('share/' + package_name + '/config/examples/forward',
         glob('config/examples/forward/*.yaml')),
        ('share/' + package_name + '/config/examples/allegro',
         glob('config/examples/allegro/*.yaml')),
        ('share/' + package_name + '/config/presets', glob('config/presets/*.yaml')),
        ('share/' + package_name + '/msg_schemas', glob('msg_schemas/*.msg')),
    ],
    package_data={package_name: ['py.typed', '*.yaml']},
    install_requires=['setuptools'],
    # colcon test runs pytest only for a package that declares it as a test dependency
    # (tests_require or extras_require['test']); otherwise it runs unittest, which finds none
    # of these tests and passes
    extras_require={'test': ['pytest']},
    zip_safe=False,  # parameters.yaml is read from beside the modules
    maintainer='compliance_planner maintainers',
    maintainer_email='maintainers@users.noreply.complianceplanner.example',
    description='Compliance planning for multi-fingered hands: fingertip springs and joint gains.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'compliance-planner = compliance_planner.cli:main',
            'compliance_planner_node = compliance_planner.node_entry:main',
        ],
    },
)
