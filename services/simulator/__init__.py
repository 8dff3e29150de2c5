"""The simulated world: MuJoCo physics of the WAM, hand, table and objects; virtual CAN; sensors."""
