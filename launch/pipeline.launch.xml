<?xml version="1.0"?>
<!-- The four nodes of invariant_recognition, each in its own process, linked by topics.
     ros2 launch invariant_recognition pipeline.launch.xml image:=/my_camera/image_raw database:=/path/models.sqlite -->
<launch>
  <arg name="image" default="/camera/image_raw" description="the camera's image topic (sensor_msgs/Image)"/>
  <arg name="camera_info" default="/camera/camera_info" description="the camera's calibration topic"/>
  <arg name="database" default="models.sqlite" description="the SQLite model base the recognizer looks up in"/>
  <arg name="allow_writes" default="false" description="accept model_base/add_model and remove_model"/>
  <arg name="params_file" default="$(find-pkg-share invariant_recognition)/config/params.yaml"
       description="every node's parameters (one section per node name)"/>

  <node pkg="invariant_recognition" exec="model_base" name="model_base">
    <param from="$(var params_file)"/>
    <param name="database" value="$(var database)"/>
    <param name="allow_writes" value="$(var allow_writes)"/>
  </node>
  <node pkg="invariant_recognition" exec="recognizer" name="recognizer">
    <param from="$(var params_file)"/>
    <remap from="camera_info" to="$(var camera_info)"/>
  </node>
  <node pkg="invariant_recognition" exec="invariant_descriptor" name="invariant_descriptor">
    <param from="$(var params_file)"/>
  </node>
  <node pkg="invariant_recognition" exec="conic_detector" name="conic_detector">
    <param from="$(var params_file)"/>
    <remap from="image" to="$(var image)"/>
    <remap from="camera_info" to="$(var camera_info)"/>
  </node>
</launch>
