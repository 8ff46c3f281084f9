# tf2_msgs/TFMessage, the message of /tf and /tf_static, with geometry2's definition. scripts/setup
# builds this package only when the environment has no tf2_msgs of its own (a ROS 2 install has).
cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

# The ROS 2 wheels on PyPI export the Python and numpy include directories of the machine that built
# them (/opt/python/...); drop the ones that do not exist here. Nothing changes with a ROS 2 install.
foreach(_pkg geometry_msgs std_msgs builtin_interfaces service_msgs)
  set(_target ${_pkg}::${_pkg}__rosidl_generator_py)
  if(TARGET ${_target})
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs)
      set(_kept "")
      foreach(_d ${_dirs})
        if(EXISTS "${_d}" OR _d MATCHES "^\\$<")
          list(APPEND _kept "${_d}")
        endif()
      endforeach()
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endif()
endforeach()

rosidl_generate_interfaces(${PROJECT_NAME} "msg/TFMessage.msg" DEPENDENCIES geometry_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
