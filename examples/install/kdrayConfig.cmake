# find_package(kdray) for an installed kdray (examples/install.sh or cargo cinstall).
#
# Imported targets, each defined when its library is installed:
#   kdray::kdray         the shared library, libkdray.so (SONAME libkdray.so.0.3 for 0.3.x)
#   kdray::kdray_static  the static library, libkdray.a, with the system libraries it needs
#                        (the threads library, libdl, libm, and on Linux librt, libutil, libgcc_s)
# Both carry the include directory of kdray.h. Also set: kdray_INCLUDE_DIR, kdray_VERSION (from
# kdrayConfigVersion.cmake), kdray_SHARED_LIBRARY and kdray_STATIC_LIBRARY (paths, or empty).
#
# Relocatable: it finds the prefix from where it lies, <libdir>/cmake/kdray (examples/install.sh)
# or <prefix>/share/cmake/kdray (cargo cinstall), so a staged (DESTDIR) or moved install works.

cmake_policy(PUSH)
cmake_policy(VERSION 3.5...3.28)

# The prefix: the nearest folder above this one that holds include/kdray.h.
set(_kdray_prefix "${CMAKE_CURRENT_LIST_DIR}")
foreach(_kdray_i RANGE 1 5)
  get_filename_component(_kdray_prefix "${_kdray_prefix}" DIRECTORY)
  if(EXISTS "${_kdray_prefix}/include/kdray.h")
    break()
  endif()
endforeach()
if(NOT EXISTS "${_kdray_prefix}/include/kdray.h")
  set(kdray_FOUND FALSE)
  set(kdray_NOT_FOUND_MESSAGE
      "kdray.h not found in any include/ folder above ${CMAKE_CURRENT_LIST_DIR}")
  cmake_policy(POP)
  return()
endif()
set(kdray_INCLUDE_DIR "${_kdray_prefix}/include")

# The libraries: beside this folder's grandparent (the libdir of <libdir>/cmake/kdray), else in
# the prefix's usual library folders.
set(kdray_SHARED_LIBRARY "")
set(kdray_STATIC_LIBRARY "")
get_filename_component(_kdray_libdir "${CMAKE_CURRENT_LIST_DIR}/../.." ABSOLUTE)
foreach(_kdray_dir IN ITEMS "${_kdray_libdir}" "${_kdray_prefix}/lib/${CMAKE_LIBRARY_ARCHITECTURE}"
                            "${_kdray_prefix}/lib64" "${_kdray_prefix}/lib")
  set(_kdray_so "${_kdray_dir}/${CMAKE_SHARED_LIBRARY_PREFIX}kdray${CMAKE_SHARED_LIBRARY_SUFFIX}")
  set(_kdray_a "${_kdray_dir}/${CMAKE_STATIC_LIBRARY_PREFIX}kdray${CMAKE_STATIC_LIBRARY_SUFFIX}")
  if(NOT kdray_SHARED_LIBRARY AND EXISTS "${_kdray_so}")
    set(kdray_SHARED_LIBRARY "${_kdray_so}")
  endif()
  if(NOT kdray_STATIC_LIBRARY AND EXISTS "${_kdray_a}")
    set(kdray_STATIC_LIBRARY "${_kdray_a}")
  endif()
endforeach()
if(NOT kdray_SHARED_LIBRARY AND NOT kdray_STATIC_LIBRARY)
  set(kdray_FOUND FALSE)
  set(kdray_NOT_FOUND_MESSAGE "neither libkdray.so nor libkdray.a found under ${_kdray_prefix}")
  cmake_policy(POP)
  return()
endif()

if(kdray_SHARED_LIBRARY AND NOT TARGET kdray::kdray)
  add_library(kdray::kdray SHARED IMPORTED)
  set_target_properties(kdray::kdray PROPERTIES
    IMPORTED_LOCATION "${kdray_SHARED_LIBRARY}"
    INTERFACE_INCLUDE_DIRECTORIES "${kdray_INCLUDE_DIR}")
endif()

if(kdray_STATIC_LIBRARY AND NOT TARGET kdray::kdray_static)
  # What the Rust standard library in the archive links against (rustc --print
  # native-static-libs: -lgcc_s -lutil -lrt -lpthread -lm -ldl -lc on Linux).
  include(CMakeFindDependencyMacro)
  find_dependency(Threads)
  set(_kdray_system_libs Threads::Threads ${CMAKE_DL_LIBS} m)
  if(CMAKE_SYSTEM_NAME STREQUAL "Linux")
    list(APPEND _kdray_system_libs rt util gcc_s)
  endif()
  add_library(kdray::kdray_static STATIC IMPORTED)
  set_target_properties(kdray::kdray_static PROPERTIES
    IMPORTED_LOCATION "${kdray_STATIC_LIBRARY}"
    IMPORTED_LINK_INTERFACE_LANGUAGES "C"
    INTERFACE_INCLUDE_DIRECTORIES "${kdray_INCLUDE_DIR}"
    INTERFACE_LINK_LIBRARIES "${_kdray_system_libs}")
endif()

unset(_kdray_i)
unset(_kdray_dir)
unset(_kdray_libdir)
unset(_kdray_so)
unset(_kdray_a)
unset(_kdray_prefix)
unset(_kdray_system_libs)
cmake_policy(POP)
