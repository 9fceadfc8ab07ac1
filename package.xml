<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vidpred_ros</name>
  <version>0.1.0</version>
  <description>Action-conditioned video prediction (CDNA, DNA, STP of Finn, Goodfellow and Levine, NIPS 2016) for visual foresight on ROS 2 robots.</description>
  <maintainer email="dev@vidpred-ros.invalid">vidpred_ros developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- PyTorch and safetensors come from pip, in a venv made with system site packages (README). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
