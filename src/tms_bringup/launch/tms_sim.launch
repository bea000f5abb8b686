<!-- The whole system in simulation: DB, task scheduler, robot planning, robot controllers,
     sensing and the PyBullet simulator bridge, on sim time.
     roslaunch tms_bringup tms_sim.launch [scenario:=default] [realtime:=true] [db_path:=...] -->
<launch>
  <arg name="scenario" default="default"/>
  <arg name="realtime" default="true"/>
  <arg name="db_path" default=""/>
  <arg name="db_url" default=""/>
  <arg name="artifact_dir" default=""/>
  <arg name="vicon_rate" default="100"/>
  <!-- fast mode (realtime false): at most this many sim seconds per wall second, 0 = no cap.
       At 20x and more rosbag record (a 100-message queue per topic) drops bursts when the
       machine is busy -->
  <arg name="max_rtf" default="10"/>
  <arg name="subtask_timeout" default="300.0"/>
  <!-- the run's bag (see tms_ts.launch) -->
  <arg name="record" default="true"/>
  <arg name="bag_dir" default="$(optenv TMS_BAGS_DIR)"/>
  <!-- a ROS parameter that holds the simulation before its first step while true: set here
       and released by the recorder once it is connected to every node (with record), or by the
       Python bringup, which passes its own, once its recorder is -->
  <arg name="hold_param" default="$(eval '/tms_recorder/hold_sim' if arg('record') else '')"/>
  <!-- a frame of the room at each subtask event, into the bag -->
  <arg name="snapshots" default="true"/>

  <param name="/use_sim_time" value="true"/>
  <param if="$(eval arg('record') and arg('hold_param') != '')" name="$(arg hold_param)"
         value="true"/>

  <include file="$(find tms_bringup)/launch/tms_ts.launch">
    <arg name="db_path" value="$(arg db_path)"/>
    <arg name="db_url" value="$(arg db_url)"/>
    <arg name="artifact_dir" value="$(arg artifact_dir)"/>
    <arg name="subtask_timeout" value="$(arg subtask_timeout)"/>
    <!-- served once the bridge has put its room into the DB -->
    <arg name="world_topic" value="/tms_sim/world_ready"/>
    <arg name="record" value="$(arg record)"/>
    <arg name="bag_dir" value="$(arg bag_dir)"/>
    <arg name="record_scenario" value="$(arg scenario)"/>
    <arg name="record_hold" value="$(eval arg('hold_param') if arg('record') else '')"/>
  </include>

  <!-- every node is respawned if it dies (issue 6): a run in flight then ends with a reason, and
       the next request is served once the node is back -->
  <node pkg="tms_sim" type="tms_sim_bridge" name="tms_sim_bridge" output="screen"
        respawn="true" respawn_delay="1">
    <param name="scenario" value="$(arg scenario)"/>
    <param name="realtime" value="$(arg realtime)"/>
    <param name="vicon_rate" value="$(arg vicon_rate)"/>
    <!-- stop a base 0.1 s (sim) after its last cmd_vel: a controller starved of CPU in fast
         mode must not overshoot -->
    <param name="cmd_timeout" value="0.1"/>
    <param name="hold_param" value="$(arg hold_param)"/>
    <param name="max_rtf" value="$(arg max_rtf)"/>
    <!-- at every start and respawn: the DB's current state of the room's entities replaced by
         the room as it is, then announced on /tms_sim/world_ready -->
    <param name="db_reset_service" value="/tms_db/reset_state"/>
  </node>
  <node if="$(arg snapshots)" pkg="tms_sim" type="tms_sim_camera" name="tms_sim_camera"
        output="screen"/>

  <node pkg="tms_ss" type="tms_ss_vicon" name="tms_ss_vicon" output="screen"
        respawn="true" respawn_delay="1"/>
  <node pkg="tms_ss" type="tms_ss_ic" name="tms_ss_ic" output="screen"
        respawn="true" respawn_delay="1"/>

  <node pkg="tms_rc" type="smartpal5_controller" name="smartpal5_controller" output="screen"
        respawn="true" respawn_delay="1">
    <param name="robot" value="smartpal5_1"/>
  </node>
  <node pkg="tms_rc" type="kxp_controller" name="kxp_controller" output="screen"
        respawn="true" respawn_delay="1">
    <param name="robot" value="kxp"/>
  </node>

  <node pkg="tms_rp" type="tms_rp_node" name="tms_rp" output="screen"
        respawn="true" respawn_delay="1"/>
</launch>
