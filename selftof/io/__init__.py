"""Reading and writing robot logs: MCAP, ROS 2 bags (sqlite3, mcap) and ROS 1 bags."""
