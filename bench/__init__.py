"""Mocap Path benchmark (make bench): see run.py."""
