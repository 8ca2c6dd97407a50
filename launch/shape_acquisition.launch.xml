<?xml version="1.0"?>
<!-- Learning a point-set model from a camera: the model base and shape_acquisition.
     ros2 launch invariant_recognition shape_acquisition.launch.xml image:=/my_camera/image_raw database:=/path/models.sqlite
     then: ros2 service call /shape_acquisition/store diagnostic_msgs/srv/AddDiagnostics
           "{load_namespace: '{\"version\": 1, \"label\": \"my_object\"}'}" -->
<launch>
  <arg name="image" default="/camera/image_raw" description="the camera's image topic (sensor_msgs/Image)"/>
  <arg name="database" default="models.sqlite" description="the SQLite model base the model is stored in"/>
  <arg name="params_file" default="$(find-pkg-share invariant_recognition)/config/params.yaml"
       description="every node's parameters (one section per node name)"/>

  <node pkg="invariant_recognition" exec="model_base" name="model_base">
    <param from="$(var params_file)"/>
    <param name="database" value="$(var database)"/>
    <param name="allow_writes" value="true"/>
  </node>
  <node pkg="invariant_recognition" exec="shape_acquisition" name="shape_acquisition">
    <param from="$(var params_file)"/>
    <remap from="image" to="$(var image)"/>
  </node>
</launch>
