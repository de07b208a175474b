"""Errors shared by the nodes and what they drive (no rclpy)."""


class HardwareError(RuntimeError):
    """A failure the hardware itself reported, with the reason (ros2_control's ERROR).

    A managed node's fault path logs its message alone; any other exception is a bug
    somewhere, and is logged with its traceback.
    """
