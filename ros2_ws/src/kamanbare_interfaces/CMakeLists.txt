cmake_minimum_required(VERSION 3.8)
project(kamanbare_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(diagnostic_msgs REQUIRED)
find_package(action_msgs REQUIRED)

set(msg_files
  "msg/ClawState.msg"
  "msg/ClawStates.msg"
  "msg/SwitchStates.msg"
  "msg/SensorFrame.msg"
  "msg/CpgState.msg"
  "msg/MissionTransition.msg"
  "msg/MissionStatus.msg"
  "msg/InspectionSample.msg"
)
set(srv_files
  "srv/SetGait.srv"
  "srv/MissionCommand.srv"
  "srv/TakeSample.srv"
)
set(action_files
  "action/ClimbTo.action"
  "action/Descend.action"
  "action/Inspect.action"
  "action/Mount.action"
  "action/Dismount.action"
)

rosidl_generate_interfaces(${PROJECT_NAME}
  ${msg_files} ${srv_files} ${action_files}
  DEPENDENCIES builtin_interfaces std_msgs sensor_msgs diagnostic_msgs action_msgs
)

# ROS 2 installed from the PyPI wheels: their exported <pkg>__rosidl_generator_py targets name the
# wheel builder's Python and numpy include directories (/opt/python/...), which do not exist here,
# and CMake refuses a target that links them. Only directories that do not exist are dropped, so
# with a ROS 2 install from packages nothing changes.
if(NOT CMAKE_VERSION VERSION_LESS 3.21)
  get_directory_property(_kb_imported IMPORTED_TARGETS)
  foreach(_kb_target IN LISTS _kb_imported)
    get_target_property(_kb_dirs ${_kb_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(_kb_dirs)
      set(_kb_kept "")
      set(_kb_dropped FALSE)
      foreach(_kb_dir IN LISTS _kb_dirs)
        if(_kb_dir MATCHES "^\\$<" OR EXISTS "${_kb_dir}")
          list(APPEND _kb_kept "${_kb_dir}")
        else()
          set(_kb_dropped TRUE)
        endif()
      endforeach()
      if(_kb_dropped)
        message(STATUS "${_kb_target}: dropped include directories that do not exist")
        set_target_properties(${_kb_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kb_kept}")
      endif()
    endif()
  endforeach()
endif()

if(BUILD_TESTING)
  find_package(ament_cmake_pytest REQUIRED)
  ament_add_pytest_test(test_interfaces test/test_interfaces.py TIMEOUT 120)
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
