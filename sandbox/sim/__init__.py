"""The simulated world: PyBullet connected quietly (`bullet`) and the table, its objects,
contacts and clearances (`world`)."""
