"""Sensor error models of the dissertation (ch. 4): wheel pulses, gyro, GNSS."""
