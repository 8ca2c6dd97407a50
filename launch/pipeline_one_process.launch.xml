<?xml version="1.0"?>
<!-- The four nodes of invariant_recognition in one process (the pipeline executable: the stages hand
     each other their results without serialising them).  The process's nodes keep their own names,
     so the launch gives it none: a name here would rename all four.
     ros2 launch invariant_recognition pipeline_one_process.launch.xml image:=/my_camera/image_raw -->
<launch>
  <arg name="image" default="/camera/image_raw" description="the camera's image topic (sensor_msgs/Image)"/>
  <arg name="camera_info" default="/camera/camera_info" description="the camera's calibration topic"/>
  <arg name="database" default="models.sqlite" description="the SQLite model base the recognizer looks up in"/>
  <arg name="params_file" default="$(find-pkg-share invariant_recognition)/config/params.yaml"
       description="every node's parameters (one section per node name)"/>

  <node pkg="invariant_recognition" exec="pipeline">
    <param from="$(var params_file)"/>
    <param name="database" value="$(var database)"/>
    <remap from="image" to="$(var image)"/>
    <remap from="camera_info" to="$(var camera_info)"/>
  </node>
</launch>
