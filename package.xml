<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>assembler_ros</name>
  <version>0.1.0</version>
  <description>
    Planning and drive stack for a robot made of 4 chained Stewart platforms:
    a pure numpy/scipy core (kinematics, statics, planning), CAN motor I/O and
    ROS 2 nodes around it.
  </description>
  <maintainer email="assembler-ros@example.org">assembler_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 runtime: client library and the message packages the nodes use. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>

  <!-- Python libraries (rosdep keys from rosdistro rosdep/python.yaml). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-can</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- No apt packages for these: both keys resolve to pip installs
       (casadi-pip -> casadi, python3-cantools-pip -> cantools). -->
  <exec_depend>casadi-pip</exec_depend>
  <exec_depend>python3-cantools-pip</exec_depend>
  <!-- Collision distances (core/collision.py): coal, the successor of hpp-fcl, from pip
       (coal-pip -> coal; the wheel brings eigenpy and cmeel). -->
  <exec_depend>coal-pip</exec_depend>
  <!-- Batches on a Dask cluster (assembler_ros/batch.py; used only when a
       scheduler is given). Keys named as the Debian/Ubuntu packages: rosdistro's
       python.yaml has none for dask yet; until it does, give rosdep install
       skip-keys for these two and apt install python3-dask python3-distributed. -->
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-catkin-pkg</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
