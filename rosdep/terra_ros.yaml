# rosdep keys for terra_ros' Python dependencies that ros/rosdistro's rosdep/python.yaml does
# not define (checked against its python.yaml: python3-filterpy-pip is there; no key for
# mcap, mcap-ros2-support or rosbags; python3-numba only for debian and ubuntu bionic/focal,
# not noble, Jazzy's platform).  All install from PyPI.  To use them:
#   echo "yaml file://$PWD/rosdep/terra_ros.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-terra-ros.list
#   rosdep update && rosdep install --from-paths src --ignore-src -y
python3-mcap-pip:
  debian: {pip: {packages: [mcap]}}
  ubuntu: {pip: {packages: [mcap]}}
python3-mcap-ros2-support-pip:
  debian: {pip: {packages: [mcap-ros2-support]}}
  ubuntu: {pip: {packages: [mcap-ros2-support]}}
python3-rosbags-pip:
  debian: {pip: {packages: [rosbags]}}
  ubuntu: {pip: {packages: [rosbags]}}
python3-numba-pip:
  debian: {pip: {packages: [numba]}}
  ubuntu: {pip: {packages: [numba]}}
