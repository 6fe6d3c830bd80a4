"""State estimation: the pose filter fusing mocap with the vehicle's odometry / estimate."""

from flightstack.estimation.pose_filter import (
    FilteredPose,
    FilterStats,
    PoseFilter,
    PoseFilterConfig,
    PoseSource,
)

__all__ = ["FilterStats", "FilteredPose", "PoseFilter", "PoseFilterConfig", "PoseSource"]
