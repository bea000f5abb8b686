<!-- A fleet of generic mobile bases in the fleet hall (sim_worlds/worlds/fleet_hall.yaml), the whole
     system on sim time: DB (seeded for the scenario), task scheduler, the simulator bridge,
     sensing (VICON of every base into the DB), ONE controller process for every base, robot
     planning.
     roslaunch tms_bringup tms_fleet.launch [scenario:=fleet_20 | fleet_50] [realtime:=true]
       [db_path:=...] [max_rtf:=...]
     A scenario given by path needs its seed_file:= and params_file:= too. -->
<launch>
  <arg name="scenario" default="fleet_20"/>
  <arg name="realtime" default="true"/>
  <arg name="db_path" default=""/>
  <arg name="db_url" default=""/>
  <arg name="artifact_dir" default=""/>
  <!-- the DB seed and the nodes' parameters generated with the scenario (python -m
       tms_sim.fleet) -->
  <arg name="seed_file" default="$(dirname)/../../../sim_worlds/seeds/$(arg scenario).yaml"/>
  <arg name="params_file" default="$(dirname)/../../../sim_worlds/params/$(arg scenario).yaml"/>
  <!-- empty: the scenario's rates (fleet: VICON 25 Hz, odometry 25 Hz, physics 100 Hz) -->
  <arg name="vicon_rate" default=""/>
  <!-- fast mode (realtime false): at most this many sim seconds per wall second (0 = no cap).
       20 bases: the bridge, the base controller and robot planning share 2 cores; beyond
       about 3x the controllers fall behind their odometry (src/tms_sim/README.md) -->
  <arg name="max_rtf" default="3"/>
  <arg name="subtask_timeout" default="300.0"/>
  <!-- the run's bag (see tms_ts.launch) -->
  <arg name="record" default="true"/>
  <arg name="bag_dir" default="$(optenv TMS_BAGS_DIR)"/>
  <!-- a ROS parameter that holds the simulation before its first step while true: set here
       and released by the recorder once it is connected to every node (with record), or by the
       Python bringup, which passes its own, once its recorder is -->
  <arg name="hold_param" default="$(eval '/tms_recorder/hold_sim' if arg('record') else '')"/>

  <param name="/use_sim_time" value="true"/>
  <param if="$(eval arg('record') and arg('hold_param') != '')" name="$(arg hold_param)"
         value="true"/>
  <rosparam command="load" file="$(arg params_file)"/>

  <include file="$(find tms_bringup)/launch/tms_ts.launch">
    <arg name="db_path" value="$(arg db_path)"/>
    <arg name="db_url" value="$(arg db_url)"/>
    <arg name="seed_file" value="$(arg seed_file)"/>
    <arg name="artifact_dir" value="$(arg artifact_dir)"/>
    <arg name="subtask_timeout" value="$(arg subtask_timeout)"/>
    <!-- served once the bridge has put its room into the DB -->
    <arg name="world_topic" value="/tms_sim/world_ready"/>
    <arg name="record" value="$(arg record)"/>
    <arg name="bag_dir" value="$(arg bag_dir)"/>
    <arg name="record_scenario" value="$(arg scenario)"/>
    <arg name="record_hold" value="$(eval arg('hold_param') if arg('record') else '')"/>
  </include>

  <node pkg="tms_sim" type="tms_sim_bridge" name="tms_sim_bridge" output="screen"
        respawn="true" respawn_delay="1">
    <param name="scenario" value="$(arg scenario)"/>
    <param name="realtime" value="$(arg realtime)"/>
    <param if="$(eval arg('vicon_rate') != '')" name="vicon_rate" value="$(arg vicon_rate)"/>
    <!-- stop a base 0.15 s (sim) after its last cmd_vel (odometry, hence commands, every
         0.04 s): a controller starved of CPU must not overshoot -->
    <param name="cmd_timeout" value="0.15"/>
    <param name="hold_param" value="$(arg hold_param)"/>
    <param name="max_rtf" value="$(arg max_rtf)"/>
    <!-- at every start and respawn: the DB's current state of the room's entities replaced by
         the room as it is, then announced on /tms_sim/world_ready -->
    <param name="db_reset_service" value="/tms_db/reset_state"/>
  </node>

  <!-- subjects (every base) from params_file -->
  <node pkg="tms_ss" type="tms_ss_vicon" name="tms_ss_vicon" output="screen"
        respawn="true" respawn_delay="1"/>

  <node pkg="tms_rc" type="base_controller" name="base_controller" output="screen"
        respawn="true" respawn_delay="1">
    <param name="scenario" value="$(arg scenario)"/>
  </node>

  <!-- a 5 cm map: A* over the hall's 2 cm cells would make robot selection (an estimate per
       base) take seconds -->
  <node pkg="tms_rp" type="tms_rp_node" name="tms_rp" output="screen"
        respawn="true" respawn_delay="1">
    <param name="scenario" value="$(arg scenario)"/>
    <param name="grid_resolution" value="0.05"/>
  </node>
</launch>
