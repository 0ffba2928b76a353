# Copyright 2026 The NV Thermometry Suite Authors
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

"""Packaging of nv_estimator (ament_python)."""

from setuptools import find_packages, setup

package_name = 'nv_estimator'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='NV thermometry suite maintainers',
    maintainer_email='maintainers@nv-suite.invalid',
    description='Estimator node of the NV thermometry suite (counts to temperature).',
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'nv-estimator = nv_estimator.estimator_node:main',
        ],
        # The node as a component of nv-container (nv_bridge.container).
        'nv_bridge.components': [
            'nv-estimator = nv_estimator.estimator_node:COMPONENT',
        ],
    },
)
