"""Database of ROS-TMS: entities, their current and past states, tasks and subtasks, in SQLite."""
