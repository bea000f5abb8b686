<!-- What a replay of a recorded run needs: a fresh DB and the sensing nodes, on sim time (the
     clock comes from rosbag play with its clock option). Used by `rosrun tms_bringup replay BAG`;
     by hand: roslaunch tms_bringup tms_replay.launch db_path:=/tmp/replay.sqlite
     then: rosbag play (clock option) BAG -->
<launch>
  <arg name="db_path" default=""/>
  <arg name="seed_file" default="$(find tms_db)/config/seed.yaml"/>
  <param name="/use_sim_time" value="true"/>
  <node pkg="tms_db" type="tms_db_manager" name="tms_db_manager" output="log" required="true">
    <param name="db_path" value="$(arg db_path)"/>
    <param name="seed_file" value="$(arg seed_file)"/>
  </node>
  <node pkg="tms_ss" type="tms_ss_vicon" name="tms_ss_vicon" output="log" required="true"/>
  <node pkg="tms_ss" type="tms_ss_ic" name="tms_ss_ic" output="log" required="true"/>
</launch>
