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

"""
A relay node for the tests: republishes every message of one type from one topic to another.

Usage: ``relay.py <package>/msg/<Type> <input topic> <output topic>``. It prints ``relay ready``
once its publisher and subscription exist, and exits cleanly on SIGINT or SIGTERM.
"""

import importlib
import sys

import rclpy
from rclpy.executors import ExternalShutdownException


def main() -> None:
    type_name, topic_in, topic_out = sys.argv[1:4]
    package, _, name = type_name.split('/')
    msg_type = getattr(importlib.import_module(f'{package}.msg'), name)
    rclpy.init()
    node = rclpy.create_node('nv_test_relay')
    try:
        publisher = node.create_publisher(msg_type, topic_out, 10)
        node.create_subscription(msg_type, topic_in, publisher.publish, 10)
        print('relay ready', flush=True)
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
