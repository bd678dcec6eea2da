# The sample renderer (examples/render.cpp) built against an installed kdray, the way a CMake
# project uses it: find_package(kdray) and one imported target.
#
#   cd examples/cmake
#   cmake -B build                      # add -DCMAKE_PREFIX_PATH=DIR for a kdray installed in DIR
#   cmake --build build
#   ./build/render --size 256 --frames 1 --out render.png
#
# -DKDRAY_STATIC=ON links libkdray.a (kdray::kdray_static) instead of libkdray.so (kdray::kdray).
# Install kdray first: bash examples/install.sh --prefix DIR, or cargo cinstall (README).
cmake_minimum_required(VERSION 3.16)
project(kdray_render LANGUAGES CXX)

option(KDRAY_STATIC "Link libkdray.a (kdray::kdray_static) instead of libkdray.so (kdray::kdray)" OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

find_package(kdray 0.3 REQUIRED)
find_package(Threads REQUIRED)

if(KDRAY_STATIC)
  set(kdray_target kdray::kdray_static)
else()
  set(kdray_target kdray::kdray)
endif()
if(NOT TARGET ${kdray_target})
  message(FATAL_ERROR "${kdray_target} is not installed beside ${kdray_DIR}")
endif()
message(STATUS "kdray ${kdray_VERSION} from ${kdray_DIR}: ${kdray_target}")

add_executable(render ../render.cpp)
target_compile_features(render PRIVATE cxx_std_17)
target_link_libraries(render PRIVATE ${kdray_target} Threads::Threads)
