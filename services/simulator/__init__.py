"""The simulated world: MuJoCo physics of the WAM, the BarrettHand, a table and objects; virtual CAN and sensors."""
