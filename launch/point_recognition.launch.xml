<?xml version="1.0"?>
<!-- Recognising stored point-set models in frames of tracked features: the model base and point_recognizer.
     ros2 launch invariant_recognition point_recognition.launch.xml features:=/my_tracker/features database:=/path/models.sqlite -->
<launch>
  <arg name="features" default="/features" description="the features of each frame (sensor_msgs/PointCloud2: x, y, id)"/>
  <arg name="database" default="models.sqlite" description="the SQLite model base holding the point-set models"/>
  <arg name="params_file" default="$(find-pkg-share invariant_recognition)/config/params.yaml"
       description="every node's parameters (one section per node name)"/>

  <node pkg="invariant_recognition" exec="model_base" name="model_base">
    <param from="$(var params_file)"/>
    <param name="database" value="$(var database)"/>
  </node>
  <node pkg="invariant_recognition" exec="point_recognizer" name="point_recognizer">
    <param from="$(var params_file)"/>
    <remap from="features" to="$(var features)"/>
  </node>
</launch>
