cmake_minimum_required(VERSION 3.8)
project(vidpred_ros)

# One ament_cmake package: rosidl generates vidpred_ros.srv, and our own Python
# sources are installed AFTER that, so that our non-empty __init__.py replaces
# the generated empty one (docs/ros.md). ament_python_install_package would
# collide with the package rosidl's Python generator installs. The Python
# package carries its assets (model, sample bags, configs); the parameter files
# are also installed to share/, where launch files look for them.
find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/PixelGoal.msg"
  "srv/PredictActions.srv"
  DEPENDENCIES builtin_interfaces geometry_msgs sensor_msgs std_msgs
)

install(DIRECTORY vidpred_ros/
  DESTINATION "${PYTHON_INSTALL_DIR}/${PROJECT_NAME}"
  PATTERN "__pycache__" EXCLUDE
)
install(PROGRAMS scripts/predictor scripts/planner scripts/sim_robot scripts/bag2shards scripts/bench_service
  DESTINATION lib/${PROJECT_NAME}
)
install(DIRECTORY launch DESTINATION share/${PROJECT_NAME})
install(FILES vidpred_ros/assets/config/predictor.yaml vidpred_ros/assets/config/visual_mpc.yaml
  DESTINATION share/${PROJECT_NAME}/config
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
