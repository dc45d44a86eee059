cmake_minimum_required(VERSION 3.20)
project(dac_ros C CXX)

# The build has two jobs:
#   1. generate the dac_ros/msg interfaces (C, typesupport and Python) with rosidl;
#   2. install the pure-Python package dac_ros beside the generated dac_ros/msg
#      and the console entry points under lib/dac_ros, so `ros2 run dac_ros dac_node` works.
# `ament_python_install_package(dac_ros)` is not used for 2.: rosidl_generator_py already
# calls it for the generated package, and a second call collides on its CMake target
# (ros2/rosidl_python#141). A plain install(DIRECTORY) after the generator does the job.

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Correspondences.msg"
  "msg/OcclusionMaps.msg"
  DEPENDENCIES builtin_interfaces std_msgs
)

# Our Python sources, installed after (and therefore over) the generator's empty __init__.py.
install(
  DIRECTORY dac_ros/
  DESTINATION "${PYTHON_INSTALL_DIR}/${PROJECT_NAME}"
  PATTERN "__pycache__" EXCLUDE
  PATTERN "msg" EXCLUDE
)
# Entry points for `ros2 run dac_ros <tool>` (each a two-line wrapper around the main function
# of dac_ros.node, .bags.cli, .match_cli or .param_cli, as pyproject.toml's [project.scripts]).
file(GLOB _entry_scripts "${CMAKE_CURRENT_SOURCE_DIR}/scripts/dac_*")
if(_entry_scripts)
  install(PROGRAMS ${_entry_scripts} DESTINATION lib/${PROJECT_NAME})
endif()
install(DIRECTORY config DESTINATION share/${PROJECT_NAME})

# After the sources are installed: the numba kernels compiled into the installed package's
# cache (dac_warm_up; numba keys it to each module's source), so the first dac_node after
# `colcon build` is up in seconds. Off: the first start compiles them, and says so. The pip
# build (setup.py) turns it off: `make setup` runs dac_warm_up on the final install.
option(DAC_ROS_WARM_UP "compile the numba kernels into their cache at install" ON)
if(DAC_ROS_WARM_UP)
  install(CODE "
    message(STATUS \"dac_warm_up: the matcher's kernels into numba's cache (1-2 min the first time)\")
    execute_process(
      COMMAND \"${CMAKE_COMMAND}\" -E env
        \"PYTHONPATH=\$ENV{DESTDIR}${CMAKE_INSTALL_PREFIX}/${PYTHON_INSTALL_DIR}\"
        \"${Python3_EXECUTABLE}\" -m dac_ros.kernel_cache
      RESULT_VARIABLE _dac_warm_up)
    if(NOT _dac_warm_up EQUAL 0)
      message(WARNING \"dac_warm_up failed (\${_dac_warm_up}): the first start compiles the kernels\")
    endif()
  ")
endif()

# Interface targets exported by the PyPI ROS wheels name include directories of the machine
# that built the wheels (/opt/python/cp311-cp311/...). CMake refuses non-existent interface
# include directories at generate time, so drop them from every imported target; the
# interpreter's and numpy's headers are added by rosidl_generator_py itself. On a regular
# ROS 2 install every listed directory exists and this loop changes nothing.
get_property(_imported_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_target IN LISTS _imported_targets)
  get_target_property(_include_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _include_dirs)
    continue()
  endif()
  set(_existing_dirs "")
  foreach(_dir IN LISTS _include_dirs)
    if(_dir MATCHES "^\\$<" OR EXISTS "${_dir}")
      list(APPEND _existing_dirs "${_dir}")
    endif()
  endforeach()
  if(NOT _existing_dirs STREQUAL _include_dirs)
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_existing_dirs}")
  endif()
endforeach()

# With the venv inside the source tree (make's .venv), the generator's public Python/numpy
# include directories lie under the source dir, which CMake refuses to export. Keep such
# directories private to the target; no-op when the interpreter lives elsewhere.
set(_py_target ${PROJECT_NAME}__rosidl_generator_py)
get_target_property(_py_include_dirs ${_py_target} INTERFACE_INCLUDE_DIRECTORIES)
if(_py_include_dirs)
  set(_exported_dirs "")
  foreach(_dir IN LISTS _py_include_dirs)
    string(FIND "${_dir}" "${CMAKE_CURRENT_SOURCE_DIR}/" _pos)
    if(_pos EQUAL 0)
      target_include_directories(${_py_target} PRIVATE "${_dir}")
    else()
      list(APPEND _exported_dirs "${_dir}")
    endif()
  endforeach()
  set_target_properties(${_py_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_exported_dirs}")
endif()

# `colcon test` runs the pytest suite against the installed package (the colcon-build tests
# themselves skip there: they would build the workspace again from inside its own test).
if(BUILD_TESTING)
  find_package(ament_cmake_pytest REQUIRED)
  ament_add_pytest_test(pytest test
    TIMEOUT 1800
    WORKING_DIRECTORY "${CMAKE_CURRENT_BINARY_DIR}"
    ENV DAC_ROS_INSIDE_COLCON_TEST=1)
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
