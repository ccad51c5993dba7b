"""The pod's CAN message dictionary: the DBC (``pod.dbc``), the codec and the dictionary that
every node, simulated peer, test and log tool uses. It sees only ``hal``: the bus is a fact of
the pod, shared by the firmware and its simulated world alike.
"""
