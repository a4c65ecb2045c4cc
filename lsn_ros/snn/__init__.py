"""Spiking tactile models (LIF, SRM, graph and baseline networks), their
neurons, losses and energy counts; no ROS."""
