"""Mocap Path: bend motion capture onto any path the animator draws."""
