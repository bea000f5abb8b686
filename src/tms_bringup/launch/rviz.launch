<!-- RViz view of a running ROS-TMS: the room, the robots, the VICON frames, the planned paths and
     the task status. Start it beside the system, on the same master:
       roslaunch tms_bringup tms_sim.launch   (or rosrun tms_bringup bringup, sim option)
       roslaunch tms_bringup rviz.launch
     It sets each robot's robot_description (namespaced: /smartpal5_1/robot_description,
     /kxp/robot_description) from sim_worlds/robots/, starts tms_markers (/tms_viz/room,
     /tms_viz/task_status) and, where a display exists, rviz with config/tms.rviz.
     Arguments:
       gui           start rviz; default: true when DISPLAY is set. Without it only the markers
                     node runs and says why rviz was not started.
       use_sim_time  "" (default) leaves /use_sim_time as the system set it (tms_sim.launch and
                     bringup with its sim option set true); true/false set it, for nodes started
                     after this launch (start the system first, or pass true for the simulator)
       sim_worlds    where the robot models are: $TMS_SIM_WORLDS, else the workspace's
                     sim_worlds/ (beside src/, found from this package) -->
<launch>
  <arg name="gui" default="$(eval optenv('DISPLAY', '') != '')"/>
  <arg name="use_sim_time" default=""/>
  <arg name="sim_worlds"
       default="$(eval optenv('TMS_SIM_WORLDS', find('tms_bringup') + '/../../sim_worlds'))"/>
  <arg name="rviz_config" default="$(find tms_bringup)/config/tms.rviz"/>

  <param if="$(eval arg('use_sim_time') != '')" name="/use_sim_time"
         value="$(arg use_sim_time)"/>

  <!-- the models the simulator loads; the sim publishes their link frames as <robot>/<link>
       under <robot>/base_link, which the RobotModel displays use as TF prefix. Read with cat,
       not textfile: a missing file is then roslaunch's one-line error, not a traceback -->
  <param name="/smartpal5_1/robot_description"
         command="cat '$(arg sim_worlds)/robots/smartpal5.urdf'"/>
  <param name="/kxp/robot_description" command="cat '$(arg sim_worlds)/robots/kxp.urdf'"/>

  <node pkg="tms_bringup" type="tms_markers" name="tms_markers" output="screen">
    <param unless="$(arg gui)" name="startup_note"
           value="rviz not started: gui is false (DISPLAY='$(optenv DISPLAY)'): rviz needs a display to open its window. The markers are published all the same; with a display: roslaunch tms_bringup rviz.launch gui:=true"/>
  </node>

  <node if="$(arg gui)" pkg="rviz" type="rviz" name="tms_rviz" args="-d $(arg rviz_config)"
        output="screen"/>
</launch>
