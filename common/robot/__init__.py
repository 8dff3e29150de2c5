"""The one robot description: WAM 7-DOF and BarrettHand BH8-280, from one source of numbers."""
