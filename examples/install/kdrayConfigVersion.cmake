# The version find_package(kdray [VERSION]) compares against; tests/linking.rs checks that it is
# Cargo.toml's. Compatible: the same major version, and before 1.0 the same minor one (as the
# SONAME, libkdray.so.0.MINOR, says), not older than the version asked for.
set(PACKAGE_VERSION "0.3.0")

set(PACKAGE_VERSION_COMPATIBLE FALSE)
set(PACKAGE_VERSION_EXACT FALSE)
string(REGEX MATCH "^([0-9]+)\\.([0-9]+)" _kdray_mm "${PACKAGE_VERSION}")
set(_kdray_major "${CMAKE_MATCH_1}")
set(_kdray_abi "${CMAKE_MATCH_1}")
if(_kdray_abi STREQUAL "0")
  set(_kdray_abi "0.${CMAKE_MATCH_2}")
endif()

if(PACKAGE_FIND_VERSION_RANGE)
  # find_package(kdray 0.1...0.2): inside the range, and compatible with its lower end.
  set(_kdray_find "${PACKAGE_FIND_VERSION_MIN}")
  if(PACKAGE_VERSION VERSION_LESS PACKAGE_FIND_VERSION_MIN
     OR (PACKAGE_FIND_VERSION_RANGE_MAX STREQUAL "INCLUDE"
         AND PACKAGE_VERSION VERSION_GREATER PACKAGE_FIND_VERSION_MAX)
     OR (PACKAGE_FIND_VERSION_RANGE_MAX STREQUAL "EXCLUDE"
         AND NOT PACKAGE_VERSION VERSION_LESS PACKAGE_FIND_VERSION_MAX))
    set(_kdray_find "")
  endif()
elseif(PACKAGE_FIND_VERSION)
  set(_kdray_find "${PACKAGE_FIND_VERSION}")
  if(PACKAGE_VERSION VERSION_LESS PACKAGE_FIND_VERSION)
    set(_kdray_find "")
  endif()
else()
  # No version asked for: any.
  set(PACKAGE_VERSION_COMPATIBLE TRUE)
  set(_kdray_find "")
endif()

if(_kdray_find)
  string(REGEX MATCH "^([0-9]+)(\\.([0-9]+))?" _kdray_mm "${_kdray_find}")
  set(_kdray_want "${CMAKE_MATCH_1}")
  if(_kdray_want STREQUAL "0" AND NOT CMAKE_MATCH_3 STREQUAL "")
    set(_kdray_want "0.${CMAKE_MATCH_3}")
  endif()
  # "0" alone asks for any 0.x (not older than 0, so every one).
  if(_kdray_want STREQUAL _kdray_abi OR _kdray_want STREQUAL _kdray_major)
    set(PACKAGE_VERSION_COMPATIBLE TRUE)
  endif()
  if(PACKAGE_FIND_VERSION STREQUAL PACKAGE_VERSION)
    set(PACKAGE_VERSION_EXACT TRUE)
  endif()
endif()

unset(_kdray_mm)
unset(_kdray_abi)
unset(_kdray_major)
unset(_kdray_find)
unset(_kdray_want)
