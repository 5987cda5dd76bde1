cmake_minimum_required(VERSION 3.16)
project(robochlam_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

# The std_msgs/builtin_interfaces targets shipped in the PyPI wheels name include
# directories (a Python include path of the build machine) that do not exist here;
# CMake refuses to generate with them, so drop the missing ones.
function(robochlam_drop_missing_includes)
  get_property(_targets DIRECTORY PROPERTY IMPORTED_TARGETS)
  foreach(_t IN LISTS _targets)
    get_target_property(_dirs ${_t} INTERFACE_INCLUDE_DIRECTORIES)
    if(_dirs)
      set(_kept "")
      foreach(_d IN LISTS _dirs)
        if(_d MATCHES "^\\$<" OR EXISTS "${_d}")
          list(APPEND _kept "${_d}")
        endif()
      endforeach()
      set_target_properties(${_t} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
    endif()
  endforeach()
endfunction()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/Actuation.msg"
  "msg/StrainGauge.msg"
  "msg/TailShape.msg"
  "msg/ThrustPrediction.msg"
  "msg/Residuals.msg"
  "msg/CorrectedTrial.msg"
  "msg/TailCalibration.msg"
  "msg/ModelEstimate.msg"
  "msg/ThrustBatch.msg"
  "srv/SetActuation.srv"
  "srv/Tare.srv"
  DEPENDENCIES std_msgs
)

robochlam_drop_missing_includes()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
