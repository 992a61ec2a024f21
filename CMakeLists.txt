# Builds the Rust library through cargo, exposes the imported target layermesh::layermesh,
# builds the C ABI test programs (ctest), and installs the library, header, a CMake package
# (find_package(layermesh)) and a pkg-config file.
cmake_minimum_required(VERSION 3.16)
project(layermesh VERSION 0.1.0 LANGUAGES C CXX)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

option(LAYERMESH_STATIC "Link the static library instead of the shared one" OFF)
option(LAYERMESH_BUILD_TESTS "Build the C ABI test programs" ON)

find_program(CARGO cargo REQUIRED)
set(LM_CARGO_DIR "${CMAKE_CURRENT_BINARY_DIR}/cargo")
set(LM_LIB_DIR "${LM_CARGO_DIR}/release")
set(LM_SHARED "${LM_LIB_DIR}/liblayermesh.so")
set(LM_STATIC "${LM_LIB_DIR}/liblayermesh.a")

# cargo decides what is stale, so it runs on every build (a no-op when nothing changed).
add_custom_target(layermesh_cargo ALL
  COMMAND ${CMAKE_COMMAND} -E env CARGO_TARGET_DIR=${LM_CARGO_DIR}
          ${CARGO} build --release --lib --manifest-path ${CMAKE_CURRENT_SOURCE_DIR}/Cargo.toml
  BYPRODUCTS "${LM_SHARED}" "${LM_STATIC}"
  WORKING_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}"
  COMMENT "cargo build --release --lib"
  USES_TERMINAL)

if(LAYERMESH_STATIC)
  add_library(layermesh_imported STATIC IMPORTED GLOBAL)
  set_target_properties(layermesh_imported PROPERTIES IMPORTED_LOCATION "${LM_STATIC}"
    INTERFACE_LINK_LIBRARIES "pthread;dl;m")
else()
  add_library(layermesh_imported SHARED IMPORTED GLOBAL)
  set_target_properties(layermesh_imported PROPERTIES IMPORTED_LOCATION "${LM_SHARED}")
endif()
set_target_properties(layermesh_imported PROPERTIES
  INTERFACE_INCLUDE_DIRECTORIES "${CMAKE_CURRENT_SOURCE_DIR}/include")
add_dependencies(layermesh_imported layermesh_cargo)
add_library(layermesh::layermesh ALIAS layermesh_imported)

if(LAYERMESH_BUILD_TESTS)
  enable_testing()
  find_package(Threads REQUIRED)
  file(GLOB LM_C_TESTS "${CMAKE_CURRENT_SOURCE_DIR}/tests/c/*.c")
  foreach(src ${LM_C_TESTS})
    get_filename_component(name "${src}" NAME_WE)
    add_executable(c_${name} "${src}")
    set_target_properties(c_${name} PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
    target_compile_options(c_${name} PRIVATE -Wall -Wextra -Wpedantic -Werror)
    target_link_libraries(c_${name} PRIVATE layermesh::layermesh Threads::Threads m)
    add_test(NAME c_${name} COMMAND c_${name})
  endforeach()
endif()

if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/examples/cpp/CMakeLists.txt")
  add_subdirectory(examples/cpp)
endif()

# Installation: library, header, CMake package, pkg-config file.
install(FILES "${LM_SHARED}" "${LM_STATIC}" DESTINATION "${CMAKE_INSTALL_LIBDIR}")
install(FILES "${CMAKE_CURRENT_SOURCE_DIR}/include/layermesh.h" DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}")
configure_package_config_file(cmake/layermeshConfig.cmake.in
  "${CMAKE_CURRENT_BINARY_DIR}/layermeshConfig.cmake"
  INSTALL_DESTINATION "${CMAKE_INSTALL_LIBDIR}/cmake/layermesh"
  PATH_VARS CMAKE_INSTALL_LIBDIR CMAKE_INSTALL_INCLUDEDIR)
write_basic_package_version_file("${CMAKE_CURRENT_BINARY_DIR}/layermeshConfigVersion.cmake"
  VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/layermeshConfig.cmake"
              "${CMAKE_CURRENT_BINARY_DIR}/layermeshConfigVersion.cmake"
        DESTINATION "${CMAKE_INSTALL_LIBDIR}/cmake/layermesh")
# The .pc file finds its prefix relative to its own directory, so the install is relocatable.
file(RELATIVE_PATH LM_PC_TO_PREFIX "/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/")
string(REGEX REPLACE "/$" "" LM_PC_TO_PREFIX "${LM_PC_TO_PREFIX}")
configure_file(cmake/layermesh.pc.in "${CMAKE_CURRENT_BINARY_DIR}/layermesh.pc" @ONLY)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/layermesh.pc" DESTINATION "${CMAKE_INSTALL_LIBDIR}/pkgconfig")
