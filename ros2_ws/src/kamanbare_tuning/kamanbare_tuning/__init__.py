"""Tuning and sweeps for Kamanbaré (ROS-free): CPG parameter search, climbing-parameter search,
offline scenario sweeps on local processes or a Ray cluster."""
