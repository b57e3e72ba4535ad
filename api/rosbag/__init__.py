"""ROS 2 bags in and out: rosbag2 (sqlite3, MCAP) reading and writing, TF lookups, message conversions.

Needs the ``ros`` extra (``pip install 'sre[ros]'``: the pure-Python ``rosbags`` package; no
ROS installation). The rest of :mod:`api` never imports this package.

- :mod:`api.rosbag.messages`: ROS 2 messages as plain dicts and back (``rosbags`` type store
  with ``grid_map_msgs`` registered from its ``.msg`` text), CDR bytes.
- :mod:`api.rosbag.tf`: a TF tree over time (``/tf``, ``/tf_static``, pose topics), lookups
  interpolated as tf2 does, errors that name the missing frame (pure numpy).
- :mod:`api.rosbag.bag`: rosbag2 folders and files in (:class:`~api.rosbag.bag.InputBag`)
  and out (:class:`~api.rosbag.bag.OutputBag`).
- :mod:`api.rosbag.replay`: the ``sre replay`` command (registered from here as a plug-in of
  ``sre``). The one module of :mod:`api` that uses :mod:`planner_adapters` (its nav2 /
  grid_map exports and planning); ``planner_adapters`` imports nothing of ``api``.
"""
