"""The arm driver: the WAM and the BarrettHand over CAN (python-can), a 500 Hz control loop, safety.

Modules: `settings` (one typed settings object), `can_link` (frames over a python-can bus),
`devices` (pucks, safety module, WAM, hand), `trajectory`, `control` (the 500 Hz loop),
`safety` (watchdog and trajectory checks), `service` (the bus interface), `__main__`.
"""
