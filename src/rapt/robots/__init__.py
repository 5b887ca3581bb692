"""Facts about supported robots, shared by the simulator and the robot log readers (pure data)."""
