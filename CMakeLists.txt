# layermesh: CMake build and packaging of the C ABI.
#
# The library itself is Rust: this project runs `cargo build --release --lib` (into a cargo
# target directory inside the CMake build tree, so it never races other cargo invocations),
# wraps the resulting liblayermesh.so / liblayermesh.a in imported targets, builds and
# registers the C ABI tests (tests/c/*.c) with ctest, and installs the library, the header, a
# CMake package (find_package(layermesh)) and a pkg-config file.
#
#   cmake -S . -B build/cmake -DCMAKE_BUILD_TYPE=Release
#   cmake --build build/cmake && (cd build/cmake && ctest --output-on-failure)
#   cmake --install build/cmake --prefix /some/prefix
#
# Targets:
#   layermesh::layermesh         the library (shared by default; -DLAYERMESH_STATIC=ON for the .a)
#   layermesh::layermesh_shared  liblayermesh.so
#   layermesh::layermesh_static  liblayermesh.a plus the system libraries Rust's std needs
#
# The cargo profile is always `release`, whatever CMAKE_BUILD_TYPE says.
cmake_minimum_required(VERSION 3.16)
project(layermesh
  VERSION 0.1.0
  DESCRIPTION "Captured 3D surface shape to layered animation models, with a stable C ABI"
  LANGUAGES C CXX)

include(GNUInstallDirs)
include(CMakePackageConfigHelpers)

option(LAYERMESH_STATIC "layermesh::layermesh links the static library instead of the shared one" OFF)
option(LAYERMESH_BUILD_TESTS "Build the C ABI tests (tests/c/*.c) and register them with ctest" ON)

# The package version must be the crate's version.
file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/Cargo.toml" _lm_version_line REGEX "^version *= *\"[^\"]*\"" LIMIT_COUNT 1)
string(REGEX REPLACE "^version *= *\"([^\"]*)\".*" "\\1" _lm_crate_version "${_lm_version_line}")
if(NOT _lm_crate_version STREQUAL PROJECT_VERSION)
  message(FATAL_ERROR "CMakeLists.txt project VERSION ${PROJECT_VERSION} differs from Cargo.toml version "
                      "'${_lm_crate_version}': update project(layermesh VERSION ...)")
endif()

find_package(Threads REQUIRED)

find_program(CARGO_EXECUTABLE cargo HINTS "$ENV{CARGO_HOME}/bin" "$ENV{HOME}/.cargo/bin")
if(NOT CARGO_EXECUTABLE)
  message(FATAL_ERROR "cargo not found: install Rust (https://rustup.rs) or pass -DCARGO_EXECUTABLE=/path/to/cargo")
endif()

# ---------------------------------------------------------------------------------------------
# The Rust library, built by cargo.
# ---------------------------------------------------------------------------------------------
set(LAYERMESH_CARGO_TARGET_DIR "${CMAKE_CURRENT_BINARY_DIR}/cargo" CACHE PATH
  "CARGO_TARGET_DIR of the library build (default: inside this build tree; share one only between builds that never run at the same time)")
set(LAYERMESH_CARGO_OUT_DIR "${LAYERMESH_CARGO_TARGET_DIR}/release")
set(LAYERMESH_SHARED_NAME "${CMAKE_SHARED_LIBRARY_PREFIX}layermesh${CMAKE_SHARED_LIBRARY_SUFFIX}")
set(LAYERMESH_STATIC_NAME "${CMAKE_STATIC_LIBRARY_PREFIX}layermesh${CMAKE_STATIC_LIBRARY_SUFFIX}")
set(LAYERMESH_SHARED_LIBRARY "${LAYERMESH_CARGO_OUT_DIR}/${LAYERMESH_SHARED_NAME}")
set(LAYERMESH_STATIC_LIBRARY "${LAYERMESH_CARGO_OUT_DIR}/${LAYERMESH_STATIC_NAME}")
# What a C program linking liblayermesh.a needs besides it (Rust's std: threads, dlopen for
# backtraces, libm; libgcc_s for unwinding). `rustc --print native-static-libs` lists them.
set(LAYERMESH_STATIC_DEPENDENCIES Threads::Threads ${CMAKE_DL_LIBS} m)
set(LAYERMESH_PC_LIBS_PRIVATE "-lpthread -ldl -lm")

# cargo knows best what is stale (sources, Cargo.lock, build.rs, features), so it runs on every
# build; a no-op build takes a fraction of a second and leaves the outputs untouched, so nothing
# relinks.
add_custom_target(layermesh_cargo ALL
  COMMAND "${CMAKE_COMMAND}" -E env "CARGO_TARGET_DIR=${LAYERMESH_CARGO_TARGET_DIR}"
          "${CARGO_EXECUTABLE}" build --release --lib --manifest-path "${CMAKE_CURRENT_SOURCE_DIR}/Cargo.toml"
  BYPRODUCTS "${LAYERMESH_SHARED_LIBRARY}" "${LAYERMESH_STATIC_LIBRARY}"
  WORKING_DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}"
  COMMENT "cargo build --release --lib (CARGO_TARGET_DIR=${LAYERMESH_CARGO_TARGET_DIR})"
  USES_TERMINAL
  VERBATIM)

set(LAYERMESH_INCLUDE_DIR "${CMAKE_CURRENT_SOURCE_DIR}/include")

# The cdylib has no SONAME: IMPORTED_NO_SONAME makes CMake link it as -llayermesh, so
# executables record "liblayermesh.so" (found through their RPATH) rather than a build path.
add_library(layermesh::layermesh_shared SHARED IMPORTED GLOBAL)
set_target_properties(layermesh::layermesh_shared PROPERTIES
  IMPORTED_LOCATION "${LAYERMESH_SHARED_LIBRARY}"
  IMPORTED_NO_SONAME TRUE
  INTERFACE_INCLUDE_DIRECTORIES "${LAYERMESH_INCLUDE_DIR}")
add_dependencies(layermesh::layermesh_shared layermesh_cargo)

add_library(layermesh::layermesh_static STATIC IMPORTED GLOBAL)
set_target_properties(layermesh::layermesh_static PROPERTIES
  IMPORTED_LOCATION "${LAYERMESH_STATIC_LIBRARY}"
  IMPORTED_LINK_INTERFACE_LANGUAGES C
  INTERFACE_INCLUDE_DIRECTORIES "${LAYERMESH_INCLUDE_DIR}"
  INTERFACE_LINK_LIBRARIES "${LAYERMESH_STATIC_DEPENDENCIES}")
add_dependencies(layermesh::layermesh_static layermesh_cargo)

if(LAYERMESH_STATIC)
  set(LAYERMESH_DEFAULT_LINKAGE static)
else()
  set(LAYERMESH_DEFAULT_LINKAGE shared)
endif()
add_library(layermesh::layermesh INTERFACE IMPORTED GLOBAL)
set_target_properties(layermesh::layermesh PROPERTIES
  INTERFACE_LINK_LIBRARIES layermesh::layermesh_${LAYERMESH_DEFAULT_LINKAGE})
add_dependencies(layermesh::layermesh layermesh_cargo)
message(STATUS "layermesh ${PROJECT_VERSION}: layermesh::layermesh is the ${LAYERMESH_DEFAULT_LINKAGE} library")

# ---------------------------------------------------------------------------------------------
# C ABI tests (the same programs tests/c_abi.rs runs under cargo test).
# ---------------------------------------------------------------------------------------------
if(LAYERMESH_BUILD_TESTS)
  enable_testing()
  if(MSVC)
    set(_lm_warnings /W4 /WX)
  else()
    set(_lm_warnings -Wall -Wextra -Wpedantic -Werror)
  endif()

  file(GLOB _lm_c_tests CONFIGURE_DEPENDS "${CMAKE_CURRENT_SOURCE_DIR}/tests/c/*.c")
  foreach(_lm_src IN LISTS _lm_c_tests)
    get_filename_component(_lm_name "${_lm_src}" NAME_WE)
    add_executable(layermesh_c_${_lm_name} "${_lm_src}")
    set_target_properties(layermesh_c_${_lm_name} PROPERTIES
      C_STANDARD 99
      C_STANDARD_REQUIRED ON
      C_EXTENSIONS OFF)
    target_compile_options(layermesh_c_${_lm_name} PRIVATE ${_lm_warnings})
    # The real meshes (../shared/data beside the repository; LAYERMESH_DATA overrides at run time).
    target_compile_definitions(layermesh_c_${_lm_name} PRIVATE
      LM_DATA_DIR="${CMAKE_CURRENT_SOURCE_DIR}/../shared/data")
    target_link_libraries(layermesh_c_${_lm_name} PRIVATE layermesh::layermesh Threads::Threads)
    if(NOT MSVC)
      target_link_libraries(layermesh_c_${_lm_name} PRIVATE m)
    endif()
    add_test(NAME c_${_lm_name} COMMAND layermesh_c_${_lm_name})
    set_tests_properties(c_${_lm_name} PROPERTIES TIMEOUT 900)
  endforeach()

  # The header is also valid C++17, warnings as errors.
  set(_lm_cxx_probe "${CMAKE_CURRENT_BINARY_DIR}/layermesh_header_cxx17.cpp")
  file(WRITE "${_lm_cxx_probe}.in"
    "#include <layermesh.h>\n"
    "static_assert(LM_ABI_VERSION >= 1, \"LM_ABI_VERSION\");\n"
    "int main() { LmMetroOptions o = lm_metro_options_default(); return o.size == sizeof o ? 0 : 1; }\n")
  configure_file("${_lm_cxx_probe}.in" "${_lm_cxx_probe}" COPYONLY)
  add_executable(layermesh_header_cxx17 "${_lm_cxx_probe}")
  set_target_properties(layermesh_header_cxx17 PROPERTIES
    CXX_STANDARD 17
    CXX_STANDARD_REQUIRED ON
    CXX_EXTENSIONS OFF)
  target_compile_options(layermesh_header_cxx17 PRIVATE ${_lm_warnings})
  target_link_libraries(layermesh_header_cxx17 PRIVATE layermesh::layermesh)
  add_test(NAME header_cxx17 COMMAND layermesh_header_cxx17)
endif()

# ---------------------------------------------------------------------------------------------
# Install: library, header, CMake package, pkg-config file.
# ---------------------------------------------------------------------------------------------
set(LAYERMESH_INSTALL_CMAKEDIR "${CMAKE_INSTALL_LIBDIR}/cmake/layermesh")

install(FILES "${LAYERMESH_SHARED_LIBRARY}"
  DESTINATION "${CMAKE_INSTALL_LIBDIR}"
  PERMISSIONS OWNER_READ OWNER_WRITE OWNER_EXECUTE GROUP_READ GROUP_EXECUTE WORLD_READ WORLD_EXECUTE)
install(FILES "${LAYERMESH_STATIC_LIBRARY}" DESTINATION "${CMAKE_INSTALL_LIBDIR}")
install(FILES "${LAYERMESH_INCLUDE_DIR}/layermesh.h" "${LAYERMESH_INCLUDE_DIR}/layermesh.hpp"
  DESTINATION "${CMAKE_INSTALL_INCLUDEDIR}")

configure_package_config_file(
  "${CMAKE_CURRENT_SOURCE_DIR}/cmake/layermeshConfig.cmake.in"
  "${CMAKE_CURRENT_BINARY_DIR}/layermeshConfig.cmake"
  INSTALL_DESTINATION "${LAYERMESH_INSTALL_CMAKEDIR}"
  PATH_VARS CMAKE_INSTALL_LIBDIR CMAKE_INSTALL_INCLUDEDIR)
# 0.y.z: only the same minor version is compatible.
write_basic_package_version_file(
  "${CMAKE_CURRENT_BINARY_DIR}/layermeshConfigVersion.cmake"
  VERSION "${PROJECT_VERSION}"
  COMPATIBILITY SameMinorVersion)
install(FILES
  "${CMAKE_CURRENT_BINARY_DIR}/layermeshConfig.cmake"
  "${CMAKE_CURRENT_BINARY_DIR}/layermeshConfigVersion.cmake"
  DESTINATION "${LAYERMESH_INSTALL_CMAKEDIR}")

# pkg-config: relocatable (paths relative to the .pc file) when the install dirs are relative.
if(IS_ABSOLUTE "${CMAKE_INSTALL_LIBDIR}" OR IS_ABSOLUTE "${CMAKE_INSTALL_INCLUDEDIR}")
  set(LAYERMESH_PC_PREFIX "${CMAKE_INSTALL_PREFIX}")
  set(LAYERMESH_PC_LIBDIR "${CMAKE_INSTALL_FULL_LIBDIR}")
  set(LAYERMESH_PC_INCLUDEDIR "${CMAKE_INSTALL_FULL_INCLUDEDIR}")
else()
  file(RELATIVE_PATH _lm_pc_up "/root/${CMAKE_INSTALL_LIBDIR}/pkgconfig" "/root")
  string(REGEX REPLACE "/$" "" _lm_pc_up "${_lm_pc_up}")
  set(LAYERMESH_PC_PREFIX "\${pcfiledir}/${_lm_pc_up}")
  set(LAYERMESH_PC_LIBDIR "\${prefix}/${CMAKE_INSTALL_LIBDIR}")
  set(LAYERMESH_PC_INCLUDEDIR "\${prefix}/${CMAKE_INSTALL_INCLUDEDIR}")
endif()
configure_file("${CMAKE_CURRENT_SOURCE_DIR}/cmake/layermesh.pc.in" "${CMAKE_CURRENT_BINARY_DIR}/layermesh.pc" @ONLY)
install(FILES "${CMAKE_CURRENT_BINARY_DIR}/layermesh.pc" DESTINATION "${CMAKE_INSTALL_LIBDIR}/pkgconfig")

# ---------------------------------------------------------------------------------------------
# C++ examples (OpenMesh, CGAL): a separate directory, added when present.
# ---------------------------------------------------------------------------------------------
if(EXISTS "${CMAKE_CURRENT_SOURCE_DIR}/examples/cpp/CMakeLists.txt")
  add_subdirectory(examples/cpp)
endif()

# ---------------------------------------------------------------------------------------------
# Peer benchmark (issue 4): examples/cpp/simplify_peers runs CGAL's and OpenMesh's simplifiers
# for benches/simplify_vs_peers.rs. Off by default; needs libcgal-dev (with libeigen3-dev) and
# libopenmesh-dev. benches/simplify_vs_peers.sh configures and builds it into target/peer-bench:
#   cmake -S . -B target/peer-bench -DCMAKE_BUILD_TYPE=Release -DLAYERMESH_BUILD_PEER_BENCH=ON
#   cmake --build target/peer-bench --target simplify_peers
# ---------------------------------------------------------------------------------------------
option(LAYERMESH_BUILD_PEER_BENCH "Build examples/cpp/simplify_peers (CGAL and OpenMesh simplifiers, for benches/simplify_vs_peers.rs)" OFF)
# (examples/cpp/CMakeLists.txt builds it too with LAYERMESH_BUILD_EXAMPLES; then it is not redefined.)
if(LAYERMESH_BUILD_PEER_BENCH AND NOT TARGET simplify_peers)
  find_package(CGAL REQUIRED)
  # The Garland-Heckbert policies solve their 4x4 systems with Eigen.
  find_package(Eigen3 3.1 REQUIRED NO_MODULE)
  include(CGAL_Eigen3_support)
  if(NOT TARGET CGAL::Eigen3_support)
    message(FATAL_ERROR "LAYERMESH_BUILD_PEER_BENCH: CGAL found no Eigen 3 (apt-get install libeigen3-dev)")
  endif()
  # OpenMesh (the Decimater lives in OpenMeshTools): its CMake package (Debian ships one) or,
  # failing that, the bare libraries.
  find_package(OpenMesh CONFIG QUIET)
  if(TARGET OpenMeshTools)
    set(_lm_openmesh OpenMeshTools)
  else()
    find_path(LAYERMESH_OPENMESH_INCLUDE_DIR OpenMesh/Tools/Decimater/DecimaterT.hh)
    find_library(LAYERMESH_OPENMESH_CORE_LIBRARY NAMES OpenMeshCore)
    find_library(LAYERMESH_OPENMESH_TOOLS_LIBRARY NAMES OpenMeshTools)
    if(NOT LAYERMESH_OPENMESH_INCLUDE_DIR OR NOT LAYERMESH_OPENMESH_CORE_LIBRARY OR NOT LAYERMESH_OPENMESH_TOOLS_LIBRARY)
      message(FATAL_ERROR "LAYERMESH_BUILD_PEER_BENCH: OpenMesh not found (apt-get install libopenmesh-dev)")
    endif()
    if(NOT TARGET layermesh_openmesh)
      add_library(layermesh_openmesh INTERFACE)
      target_include_directories(layermesh_openmesh INTERFACE "${LAYERMESH_OPENMESH_INCLUDE_DIR}")
      target_link_libraries(layermesh_openmesh INTERFACE
        "${LAYERMESH_OPENMESH_TOOLS_LIBRARY}" "${LAYERMESH_OPENMESH_CORE_LIBRARY}")
    endif()
    set(_lm_openmesh layermesh_openmesh)
  endif()
  add_executable(simplify_peers "${CMAKE_CURRENT_SOURCE_DIR}/examples/cpp/simplify_peers.cpp")
  set_target_properties(simplify_peers PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF)
  target_compile_definitions(simplify_peers PRIVATE _USE_MATH_DEFINES)
  target_link_libraries(simplify_peers PRIVATE CGAL::CGAL CGAL::Eigen3_support ${_lm_openmesh})
  message(STATUS "layermesh: peer benchmark simplify_peers with CGAL ${CGAL_VERSION} and ${_lm_openmesh}")
endif()
