"""Simulation: delay channel, fixed-step closed loop, records and metrics."""
