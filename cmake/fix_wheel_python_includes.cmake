# Injected into the planning_msgs build with -DCMAKE_PROJECT_INCLUDE=<this file>
# by tools/setup_env.py; planning_msgs' own CMakeLists.txt stays a plain
# ament_cmake package that also builds unchanged with colcon on a native
# ROS 2 Jazzy install.
#
# Why: the ROS 2 Jazzy wheels on PyPI were built on a manylinux build farm.
# Their exported *__rosidl_generator_py targets name that farm's include
# directories (/opt/python/cpXY-cpXY/include/pythonX.Y and numpy's include
# dir under it) in INTERFACE_INCLUDE_DIRECTORIES. CMake refuses to generate
# with non-existent imported include paths. At the end of configuration we
# replace them on every imported target with this interpreter's headers and
# numpy's, leaving the installed files untouched.

function(_hplan_replace_build_farm_python_includes)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  foreach(_target IN LISTS _targets)
    get_target_property(_includes ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _includes)
      continue()
    endif()
    set(_fixed "")
    foreach(_dir IN LISTS _includes)
      if(_dir MATCHES "^/opt/python/[^/]+/include/python[0-9.]+$")
        list(APPEND _fixed ${Python3_INCLUDE_DIRS})
      elseif(_dir MATCHES "^/opt/python/.*/numpy/(_core/|core/)?include$")
        list(APPEND _fixed ${Python3_NumPy_INCLUDE_DIRS})
      elseif(_dir MATCHES "^/opt/python/")
        message(FATAL_ERROR "imported target ${_target} names an unknown build-farm path ${_dir}")
      else()
        list(APPEND _fixed "${_dir}")
      endif()
    endforeach()
    list(REMOVE_DUPLICATES _fixed)
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_fixed}")
  endforeach()
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _hplan_replace_build_farm_python_includes)
