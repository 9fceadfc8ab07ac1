# Jazzy's message packages from pip (the ros-jazzy-* wheels) export CMake targets whose include
# folders are those of the machine the wheels were built on: the Python and NumPy headers of its
# interpreter (/opt/python/cp3XX-cp3XX/...). CMake refuses to generate a build that uses a target
# with a missing include folder, so every rosidl_generate_interfaces() against those wheels fails.
# vidpred_drop_missing_include_dirs() replaces such folders of the imported targets with this
# build's own Python and NumPy headers. Where every folder exists (an apt or source install of
# ROS 2) it changes nothing.

function(vidpred_drop_missing_include_dirs)
  if(CMAKE_VERSION VERSION_LESS 3.21)
    message(STATUS "CMake ${CMAKE_VERSION} cannot list imported targets (3.21 can): include folders left as they are")
    return()
  endif()
  get_directory_property(targets IMPORTED_TARGETS)
  set(python_headers "")
  foreach(target IN LISTS targets)
    get_target_property(dirs ${target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT dirs)
      continue()
    endif()
    set(kept "")
    set(missing FALSE)
    foreach(dir IN LISTS dirs)
      if(IS_ABSOLUTE "${dir}" AND NOT EXISTS "${dir}")
        set(missing TRUE)
      else()
        list(APPEND kept "${dir}")
      endif()
    endforeach()
    if(missing)
      if(NOT python_headers)
        find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
        set(python_headers ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
      endif()
      list(APPEND kept ${python_headers})
      list(REMOVE_DUPLICATES kept)
      set_target_properties(${target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${kept}")
      message(STATUS "${target}: missing include folders replaced by ${python_headers}")
    endif()
  endforeach()
endfunction()
