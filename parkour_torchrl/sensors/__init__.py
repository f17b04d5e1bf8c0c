"""Sensors that any backend serves: the head depth camera, as rays cast through :class:`SimBackend`."""

from parkour_torchrl.sensors.depth_camera import DepthCamera, DepthCameraConfig, mount_rotation

__all__ = ["DepthCamera", "DepthCameraConfig", "mount_rotation"]
