<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>primal</name>
  <version>0.1.0</version>
  <description>ROS-free core of PRIMAL fleet: gridworld rules, observation, rewards, MAPF planners (A*, CBS, ODrM*), the PRIMAL network, training and evaluation.</description>
  <maintainer email="primal-fleet@example.org">primal fleet developers</maintainer>
  <license>BSD-3-Clause</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
