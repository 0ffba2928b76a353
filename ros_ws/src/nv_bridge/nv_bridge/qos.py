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
Quality of service of every topic of the suite, defined once and used by every node.

========================  =============================================================  =======
topic                     QoS (publisher; subscribers volatile unless said)              why
========================  =============================================================  =======
``program``               reliable, transient-local, keep last 1                         latched
``program_status``        reliable, transient-local, keep last 1000                      verdicts
``counts``                reliable, transient-local, keep last 100                       data
``sim/true_temperature``  reliable, transient-local, keep last 100                       data
``estimate``, ``fisher``  reliable, transient-local, keep last 50                        results
``temperature``           reliable, transient-local, keep last 10 (volatile readers: any  any tool
                          tool's default works)
``/diagnostics``          the ROS default (reliable, volatile, keep last 10)             any tool
========================  =============================================================  =======

``program`` is *latched*: the sequencer's publisher keeps its current program (depth 1,
transient-local durability), so a backend that starts, or restarts after a crash, later than the
sequencer receives the running program at once; the backend subscribes with a queue of 1000
(:data:`PROGRAM_SUBSCRIPTION_QOS`), so a burst of programs is answered one by one. A
subscriber must ask for transient-local durability too to get the latched program (a volatile
subscriber still receives new programs).

The data and results topics are published transient-local too (``*_PUBLISHER_QOS``), with the
same depths: a subscriber that asks for transient-local durability (the recorder does when
every publisher offers it, as rosbag2 does) and matches a publisher late receives the last
messages it published before (up to the depth), so a recording holds the first batches of a
backend it discovered a moment after it started, and the first estimates of a restarted
estimator. The suite's own subscribers stay volatile (``COUNTS_QOS``, ``RESULTS_QOS``,
``STATUS_QOS``): a restarted estimator does not re-read old batches. ``counts`` and the
results are reliable with bounded queues: a subscriber that falls behind by more than the queue
loses the oldest messages, which ``PhotonCounts.batch_seq`` makes visible.
"""

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def reliable(depth: int, *, latched: bool = False) -> QoSProfile:
    """Return a reliable keep-last-``depth`` profile, transient-local if ``latched``."""
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched
                                  else DurabilityPolicy.VOLATILE))


#: ``program``: reliable, transient-local, keep last 1 (the sequencer latches its program).
PROGRAM_QOS = reliable(1, latched=True)
#: ``program`` on the backend's side: reliable, transient-local (it receives the latched
#: program), keep last 1000, so that a burst of programs is queued and every one is judged and
#: answered instead of being coalesced into the latest, even while the backend is slowed by a
#: loaded machine (the queue bounds the memory a flood can take: ~1 MB of programs).
PROGRAM_SUBSCRIPTION_QOS = reliable(1000, latched=True)
#: ``program_status``: reliable, keep last 1000 (a verdict for every program of a burst).
STATUS_QOS = reliable(1000)
#: ``program_status`` as the backends publish it: the same, transient-local.
STATUS_PUBLISHER_QOS = reliable(1000, latched=True)
#: ``counts`` and ``sim/true_temperature``: reliable, keep last 100.
COUNTS_QOS = reliable(100)
#: ``counts`` and ``sim/true_temperature`` as the backends publish them: the same,
#: transient-local (a recorder that matches late gets the last 100).
COUNTS_PUBLISHER_QOS = reliable(100, latched=True)
#: ``counts`` for a look at the newest batch only (the sequencer's check of what runs):
#: reliable, keep last 1, so older batches are dropped in DDS, never taken in Python.
LATEST_COUNTS_QOS = reliable(1)
#: ``estimate`` and ``fisher``: reliable, keep last 50.
RESULTS_QOS = reliable(50)
#: ``estimate`` and ``fisher`` as the estimator publishes them: the same, transient-local.
RESULTS_PUBLISHER_QOS = reliable(50, latched=True)
#: ``temperature`` and ``/diagnostics``: the ROS default that every ROS tool subscribes with.
DEFAULT_QOS = 10
#: ``temperature`` as the estimator publishes it: reliable, transient-local, keep last 10
#: (matches the default of every ROS tool, which subscribes volatile).
TEMPERATURE_PUBLISHER_QOS = reliable(10, latched=True)
