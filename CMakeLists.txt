cmake_minimum_required(VERSION 3.8)
project(vidpred_ros)

# One ament_cmake package: rosidl generates vidpred_ros.srv/.msg, and our own Python sources are
# installed AFTER that, so that our non-empty __init__.py replaces the generated empty one
# (docs/ros.md). ament_python_install_package would collide with the package rosidl's Python
# generator installs. The shipped model, sample bags and configs go to share/vidpred_ros/, where
# vidpred_ros.assets and the launch files find them.
#
# VIDPRED_PYTHON_PACKAGE=OFF leaves our Python sources out: `vidpred ros build` uses that to add
# the interfaces, executables and share/ files to a pip install that already has the package.
option(VIDPRED_PYTHON_PACKAGE "install the vidpred_ros Python package itself" ON)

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
include(cmake/prebuilt_include_dirs.cmake)
vidpred_drop_missing_include_dirs()

if(VIDPRED_PYTHON_PACKAGE)
  install(DIRECTORY vidpred_ros/
    DESTINATION "${PYTHON_INSTALL_DIR}/${PROJECT_NAME}"
    PATTERN "__pycache__" EXCLUDE
  )
endif()
install(PROGRAMS scripts/predictor scripts/planner scripts/sim_robot scripts/collector scripts/bag2shards scripts/bench_service
  scripts/bench_mpc
  DESTINATION lib/${PROJECT_NAME}
)
install(DIRECTORY launch models config bags DESTINATION share/${PROJECT_NAME})

ament_export_dependencies(rosidl_default_runtime)
ament_package()
