<!-- Database, task scheduler and text requests of ROS-TMS (nothing robot-side: serve /rp_cmd
     yourself).
     roslaunch tms_bringup tms_ts.launch [db_path:=/path/db.sqlite | db_url:=postgresql://...]
       [artifact_dir:=/path]
     The DB and the scheduler are respawned if they die: the scheduler then reads its journal back
     (queued runs continue, runs that were executing end aborted "scheduler restarted"). -->
<launch>
  <!-- empty = the nodes' defaults: $ROS_HOME/tms_db.sqlite, $TMS_BAGS_DIR/<start time>_tms_ts -->
  <arg name="db_path" default=""/>
  <!-- a database URL overrides db_path: postgresql://user@host:port/dbname (several hosts share
       one DB) or sqlite:///abs/path -->
  <arg name="db_url" default=""/>
  <arg name="seed_file" default="$(find tms_db)/config/seed.yaml"/>
  <arg name="artifact_dir" default=""/>
  <arg name="rp_service" default="rp_cmd"/>
  <arg name="subtask_timeout" default="300.0"/>
  <arg name="service_wait_timeout" default="5.0"/>
  <!-- a latched topic (tms_msg_db/WorldState) the scheduler waits for before it serves: the DB
       holds the world that is there (tms_sim.launch: the simulator's /tms_sim/world_ready);
       empty = serve at once -->
  <arg name="world_topic" default=""/>
  <!-- the run's bag: rosbag record of the TMS topics by name into bag_dir (empty:
       $TMS_BAGS_DIR, else ~/.ros/tms_bags), closed on Ctrl-C (tms_bringup.recorder_node). The
       Python bringup passes record:=false: it records itself. tms_sim.launch / tms_fleet.launch
       pass the scenario whose topics to record and the parameter the simulator is held on -->
  <arg name="record" default="true"/>
  <arg name="bag_dir" default="$(optenv TMS_BAGS_DIR)"/>
  <arg name="record_scenario" default=""/>
  <arg name="record_hold" default=""/>

  <node pkg="tms_db" type="tms_db_manager" name="tms_db_manager" output="screen" respawn="true"
        respawn_delay="1">
    <param name="db_path" value="$(arg db_path)"/>
    <param name="db_url" value="$(arg db_url)"/>
    <param name="seed_file" value="$(arg seed_file)"/>
  </node>

  <node pkg="tms_ts" type="tms_ts_master" name="tms_ts_master" output="screen" respawn="true"
        respawn_delay="1">
    <param name="artifact_dir" value="$(arg artifact_dir)"/>
    <param name="rp_service" value="$(arg rp_service)"/>
    <param name="subtask_timeout" value="$(arg subtask_timeout)"/>
    <param name="service_wait_timeout" value="$(arg service_wait_timeout)"/>
    <param name="world_topic" value="$(arg world_topic)"/>
  </node>

  <node if="$(arg record)" pkg="tms_bringup" type="recorder" name="tms_recorder" output="screen"
        respawn="true" respawn_delay="2"
        args="--bag-dir '$(arg bag_dir)' --scenario '$(arg record_scenario)' --hold-param '$(arg record_hold)'"/>

  <!-- plain-text requests: rostopic pub /tms_ur/request_text std_msgs/String "data: '...'" -->
  <node pkg="tms_ur" type="tms_ur_text" name="tms_ur_text" output="screen"/>
</launch>
