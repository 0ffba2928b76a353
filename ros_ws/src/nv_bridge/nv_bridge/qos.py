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

========================  ==========================================================  =========
topic                     QoS                                                         why
========================  ==========================================================  =========
``program``               reliable, transient-local, keep last 1                      latched
``program_status``        reliable, volatile, keep last 1000                          verdicts
``counts``                reliable, volatile, keep last 100                           data
``sim/true_temperature``  reliable, volatile, keep last 100                           data
``estimate``, ``fisher``  reliable, volatile, keep last 50                            results
``temperature``           the ROS default (reliable, volatile, keep last 10)          any tool
``/diagnostics``          the ROS default (reliable, volatile, keep last 10)          any tool
========================  ==========================================================  =========

``program`` is *latched*: the sequencer's publisher keeps its current program (depth 1,
transient-local durability), so a backend that starts, or restarts after a crash, later than the
sequencer receives the running program at once; the backend subscribes with a queue of 1000
(:data:`PROGRAM_SUBSCRIPTION_QOS`), so a burst of programs is answered one by one. A
subscriber must ask for transient-local durability too to get the latched program (a volatile
subscriber still receives new programs). ``counts`` and the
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
#: ``counts`` and ``sim/true_temperature``: reliable, keep last 100.
COUNTS_QOS = reliable(100)
#: ``counts`` for a look at the newest batch only (the sequencer's check of what runs):
#: reliable, keep last 1, so older batches are dropped in DDS, never taken in Python.
LATEST_COUNTS_QOS = reliable(1)
#: ``estimate`` and ``fisher``: reliable, keep last 50.
RESULTS_QOS = reliable(50)
#: ``temperature`` and ``/diagnostics``: the ROS default that every ROS tool subscribes with.
DEFAULT_QOS = 10
