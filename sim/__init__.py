"""MuJoCo deployment harness: scenes, a robot with unmodelled dynamics, LiDAR, planners, episodes."""
