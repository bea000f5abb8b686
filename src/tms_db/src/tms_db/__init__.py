"""Database of ROS-TMS: entities, their current and past states, tasks and subtasks, and the
task-run journal, in SQLite (embedded) or PostgreSQL (shared by several hosts)."""
