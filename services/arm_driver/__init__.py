"""The arm driver: the WAM and the BarrettHand over CAN (python-can), a 500 Hz control loop, safety.

Modules: `settings` (one typed settings object), `errors` (the ArmDriverError family), `can_link`
(Barrett frames over a python-can bus), `devices` (pucks, safety module, WAM, hand), `trajectory`
(quintics within the limits), `safety` (watchdog and trajectory checks), `control` (the 500 Hz
loop), `hand_control` (hand commands), `driver` (bring-up), `service` (the bus interface) and
`__main__` (the process).
"""
