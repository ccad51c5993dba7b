"""The pod's CAN bus as a fact of the pod, shared by the firmware and its simulated world: the
DBC and everything that reads it. It sees only ``hal``; nodes, simulated peers, tests and
log tools all import it, and nothing else keeps a message table of its own.

* ``pod.dbc`` -- the message dictionary: identifiers, layouts, ranges, choices, senders and
  receivers. A message's receivers are the nodes (and simulated peers) that subscribe to it,
  and only those: ``tests/bus/test_receivers.py`` checks both ways against the built pod.
  Messages no node subscribes to are telemetry, recorded by the bus monitors (the base
  station, the black box), which are the receivers of nothing. (The receivers once listed
  every node on heartbeats, ``VC_STATE`` and the emergencies, ``nav`` on ``FRONT_ENV`` and
  ``vehicle`` on ``REAR_PRESSURE``, which no node listened to.)
* ``dictionary.py`` -- ``MessageDictionary``: encode by name (saturating to the DBC ranges,
  counted; ``SignalValueError`` for a value no frame can carry) and hardened decode by
  identifier (``RxCounters``: a bad frame is counted by reason, never raised).
* ``saturate.py`` -- the saturation rules and ``SignalValueError``.
* ``codec.py`` -- ``MessageCodec``: cantools' strict encode and decode, precompiled per
  message (pinned byte for byte by ``tests/perf_equivalence/test_codec_equivalence.py``).
"""
