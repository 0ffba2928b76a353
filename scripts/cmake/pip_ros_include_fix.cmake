# Copyright 2026 The NV Thermometry Suite Authors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

# Workaround for ROS 2 Jazzy installed from PyPI wheels (ros-jazzy-*), used only by the pip-only
# set-up (scripts/build.sh passes it as -DCMAKE_PROJECT_INCLUDE=<this file>).
#
# The wheels' exported CMake targets (e.g. std_msgs::std_msgs__rosidl_generator_py) hard-code the
# include directories of the interpreter the wheels were built with
# (/opt/python/cp311-cp311/include/python3.11 and the numpy include directory below it). CMake's
# generate step then fails with "includes non-existent path". At the end of the configure step
# this file rewrites INTERFACE_INCLUDE_DIRECTORIES of every imported target of the project to the
# include directories of the Python that runs the build. Installed files are left untouched.
# On a regular ROS 2 Jazzy installation this file is not needed and not used.

function(_nv_pip_ros_fix_includes)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  set(_fixed 0)
  foreach(_target IN LISTS _targets)
    get_target_property(_type ${_target} TYPE)
    if(_type STREQUAL "INTERFACE_LIBRARY" OR _type MATCHES "LIBRARY$")
      get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
      if(_dirs)
        set(_new_dirs "")
        set(_changed FALSE)
        foreach(_dir IN LISTS _dirs)
          if(_dir MATCHES "^/opt/python/.*/numpy/.*include$")
            list(APPEND _new_dirs ${Python3_NumPy_INCLUDE_DIRS})
            set(_changed TRUE)
          elseif(_dir MATCHES "^/opt/python/.*/include/python[0-9.]+$")
            list(APPEND _new_dirs ${Python3_INCLUDE_DIRS})
            set(_changed TRUE)
          else()
            list(APPEND _new_dirs "${_dir}")
          endif()
        endforeach()
        if(_changed)
          list(REMOVE_DUPLICATES _new_dirs)
          set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_new_dirs}")
          math(EXPR _fixed "${_fixed} + 1")
        endif()
      endif()
    endif()
  endforeach()
  message(STATUS "pip_ros_include_fix: rewrote the Python include paths of ${_fixed} imported targets")
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _nv_pip_ros_fix_includes)
