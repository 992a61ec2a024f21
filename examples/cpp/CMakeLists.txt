# C++ over the C ABI (issue 22), added by the top-level CMakeLists.txt:
#
#   tests/cpp/wrapper_test.cpp           cpp_wrapper: include/layermesh.hpp's tests, g++ (or the
#                                        configured C++ compiler) with ASan + UBSan
#   tests/cpp/wrapper_noexcept_test.cpp  cpp_wrapper_noexcept: the try_ API with -fno-exceptions
#   (clang++ when found)                 cpp_wrapper_clang: wrapper_test.cpp built by clang++, ASan + UBSan
#   examples/cpp/openmesh_layered.cpp    openmesh_layered (needs OpenMesh)
#   examples/cpp/cgal_metro.cpp          cgal_metro (needs CGAL)
#   examples/cpp/simplify_peers.cpp      simplify_peers, smoke-tested on one small mesh (needs both)
#   examples/cpp/metro_overhead.cpp      metro_overhead: lm::metro against lm_metro (a benchmark,
#                                        smoke-tested with one run)
#
# All of these are CTest tests labelled `integration` (ctest -L integration). The wrapper tests
# are built with LAYERMESH_BUILD_TESTS; the examples with LAYERMESH_BUILD_EXAMPLES (OFF by
# default; scripts/cpp_integration.sh turns it on), each only when its library is found
# (LAYERMESH_REQUIRE_EXAMPLES=ON turns a missing library into an error, as CI wants).

option(LAYERMESH_BUILD_EXAMPLES "Build the C++ examples (OpenMesh, CGAL) and register them with ctest (label integration)" OFF)
option(LAYERMESH_REQUIRE_EXAMPLES "With LAYERMESH_BUILD_EXAMPLES: fail when OpenMesh or CGAL is missing instead of skipping" OFF)
option(LAYERMESH_SANITIZE_CPP_TESTS "Build the C++ wrapper tests with -fsanitize=address,undefined" ON)

set(_lm_cxx_warnings -Wall -Wextra -Werror -pedantic)
set(_lm_data_dir "${PROJECT_SOURCE_DIR}/../shared/data")
set(_lm_sanitize -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer)

function(_lm_cxx17 target)
  set_target_properties(${target} PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF)
  target_compile_definitions(${target} PRIVATE LM_DATA_DIR="${_lm_data_dir}")
endfunction()

# ---------------------------------------------------------------------------------------------
# The wrapper's own tests (no third-party library).
# ---------------------------------------------------------------------------------------------
if(LAYERMESH_BUILD_TESTS AND NOT MSVC)
  add_executable(layermesh_cpp_wrapper "${PROJECT_SOURCE_DIR}/tests/cpp/wrapper_test.cpp")
  _lm_cxx17(layermesh_cpp_wrapper)
  target_compile_options(layermesh_cpp_wrapper PRIVATE ${_lm_cxx_warnings})
  target_link_libraries(layermesh_cpp_wrapper PRIVATE layermesh::layermesh)
  if(LAYERMESH_SANITIZE_CPP_TESTS)
    target_compile_options(layermesh_cpp_wrapper PRIVATE ${_lm_sanitize})
    target_link_options(layermesh_cpp_wrapper PRIVATE ${_lm_sanitize})
  endif()
  add_test(NAME cpp_wrapper COMMAND layermesh_cpp_wrapper)

  add_executable(layermesh_cpp_wrapper_noexcept "${PROJECT_SOURCE_DIR}/tests/cpp/wrapper_noexcept_test.cpp")
  _lm_cxx17(layermesh_cpp_wrapper_noexcept)
  target_compile_options(layermesh_cpp_wrapper_noexcept PRIVATE ${_lm_cxx_warnings} -fno-exceptions)
  target_link_libraries(layermesh_cpp_wrapper_noexcept PRIVATE layermesh::layermesh)
  if(LAYERMESH_SANITIZE_CPP_TESTS)
    target_compile_options(layermesh_cpp_wrapper_noexcept PRIVATE ${_lm_sanitize})
    target_link_options(layermesh_cpp_wrapper_noexcept PRIVATE ${_lm_sanitize})
  endif()
  add_test(NAME cpp_wrapper_noexcept COMMAND layermesh_cpp_wrapper_noexcept)
  set(_lm_cpp_tests cpp_wrapper cpp_wrapper_noexcept)

  # The same tests built by clang++ when the project's compiler is another one (g++ on Debian).
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    find_program(LAYERMESH_CLANGXX NAMES clang++ clang++-16 clang++-15 clang++-14)
  endif()
  if(LAYERMESH_CLANGXX)
    set(_lm_clang_exe "${CMAKE_CURRENT_BINARY_DIR}/layermesh_cpp_wrapper_clang")
    set(_lm_clang_flags -std=c++17 -O1 -g ${_lm_cxx_warnings} -I${LAYERMESH_INCLUDE_DIR}
        -DLM_DATA_DIR="${_lm_data_dir}")
    if(LAYERMESH_SANITIZE_CPP_TESTS)
      list(APPEND _lm_clang_flags ${_lm_sanitize})
    endif()
    add_custom_command(OUTPUT "${_lm_clang_exe}"
      COMMAND "${LAYERMESH_CLANGXX}" ${_lm_clang_flags} "${PROJECT_SOURCE_DIR}/tests/cpp/wrapper_test.cpp"
              -o "${_lm_clang_exe}" -L${LAYERMESH_CARGO_OUT_DIR} -llayermesh
              -Wl,-rpath,${LAYERMESH_CARGO_OUT_DIR} -lpthread -ldl -lm
      DEPENDS "${PROJECT_SOURCE_DIR}/tests/cpp/wrapper_test.cpp" "${PROJECT_SOURCE_DIR}/tests/cpp/check.hpp"
              "${LAYERMESH_INCLUDE_DIR}/layermesh.hpp"
              "${LAYERMESH_INCLUDE_DIR}/layermesh.h" "${CMAKE_CURRENT_SOURCE_DIR}/shapes.hpp" layermesh_cargo
      COMMENT "clang++: tests/cpp/wrapper_test.cpp"
      VERBATIM)
    add_custom_target(layermesh_cpp_wrapper_clang ALL DEPENDS "${_lm_clang_exe}")
    add_test(NAME cpp_wrapper_clang COMMAND "${_lm_clang_exe}")
    list(APPEND _lm_cpp_tests cpp_wrapper_clang)
    message(STATUS "layermesh: C++ wrapper tests also with ${LAYERMESH_CLANGXX}")
  endif()
  # The Rust library is not instrumented; LSan still checks the C++ side's handles.
  set_tests_properties(${_lm_cpp_tests} PROPERTIES
    LABELS "cpp;integration" TIMEOUT 600
    ENVIRONMENT "ASAN_OPTIONS=detect_leaks=1:abort_on_error=0;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
endif()

if(NOT LAYERMESH_BUILD_EXAMPLES)
  return()
endif()
enable_testing()

# ---------------------------------------------------------------------------------------------
# Third-party libraries.
# ---------------------------------------------------------------------------------------------
find_package(OpenMesh CONFIG QUIET)
if(TARGET OpenMeshTools)
  set(_lm_openmesh OpenMeshTools OpenMeshCore)
else()
  find_path(LAYERMESH_OPENMESH_INCLUDE_DIR OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh)
  find_library(LAYERMESH_OPENMESH_CORE_LIBRARY NAMES OpenMeshCore)
  find_library(LAYERMESH_OPENMESH_TOOLS_LIBRARY NAMES OpenMeshTools)
  if(LAYERMESH_OPENMESH_INCLUDE_DIR AND LAYERMESH_OPENMESH_CORE_LIBRARY AND LAYERMESH_OPENMESH_TOOLS_LIBRARY)
    if(NOT TARGET layermesh_openmesh)
      add_library(layermesh_openmesh INTERFACE)
      target_include_directories(layermesh_openmesh SYSTEM INTERFACE "${LAYERMESH_OPENMESH_INCLUDE_DIR}")
      target_link_libraries(layermesh_openmesh INTERFACE
        "${LAYERMESH_OPENMESH_TOOLS_LIBRARY}" "${LAYERMESH_OPENMESH_CORE_LIBRARY}")
    endif()
    set(_lm_openmesh layermesh_openmesh)
  endif()
endif()
find_package(CGAL QUIET)

set(_lm_missing "")
if(NOT _lm_openmesh)
  list(APPEND _lm_missing "OpenMesh (apt-get install libopenmesh-dev)")
endif()
if(NOT CGAL_FOUND)
  list(APPEND _lm_missing "CGAL (apt-get install libcgal-dev libeigen3-dev)")
endif()
if(_lm_missing)
  if(LAYERMESH_REQUIRE_EXAMPLES)
    message(FATAL_ERROR "LAYERMESH_REQUIRE_EXAMPLES: not found: ${_lm_missing}")
  endif()
  message(WARNING "layermesh: C++ examples skipped, not found: ${_lm_missing}")
endif()

# A release build of each example, whatever CMAKE_BUILD_TYPE (CGAL translation units are slow:
# each is compiled once).
function(_lm_example target source)
  add_executable(${target} "${CMAKE_CURRENT_SOURCE_DIR}/${source}")
  _lm_cxx17(${target})
  target_compile_options(${target} PRIVATE ${_lm_cxx_warnings} -O2)
  target_compile_definitions(${target} PRIVATE NDEBUG)
  target_link_libraries(${target} PRIVATE layermesh::layermesh)
endfunction()

set(_lm_example_tests "")
if(_lm_openmesh)
  _lm_example(openmesh_layered openmesh_layered.cpp)
  target_link_libraries(openmesh_layered PRIVATE ${_lm_openmesh})
  target_compile_definitions(openmesh_layered PRIVATE _USE_MATH_DEFINES)
  # g++ 12 at -O2 reports OpenMesh's PropertyT<Vec3f>::push_back (Property.hh, value-initialised
  # T() inlined into this file) as maybe-uninitialized: a false positive in the library's header.
  target_compile_options(openmesh_layered PRIVATE $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>)
  add_test(NAME openmesh_layered
    COMMAND openmesh_layered --out "${CMAKE_CURRENT_BINARY_DIR}/openmesh_out" --handover-vertices 1000000)
  list(APPEND _lm_example_tests openmesh_layered)
  message(STATUS "layermesh: example openmesh_layered with ${_lm_openmesh}")
endif()

if(CGAL_FOUND)
  _lm_example(cgal_metro cgal_metro.cpp)
  target_link_libraries(cgal_metro PRIVATE CGAL::CGAL)
  add_test(NAME cgal_metro COMMAND cgal_metro)
  list(APPEND _lm_example_tests cgal_metro)
  message(STATUS "layermesh: example cgal_metro with CGAL ${CGAL_VERSION}")
endif()

_lm_example(metro_overhead metro_overhead.cpp)
add_test(NAME metro_overhead COMMAND metro_overhead --runs 1)
list(APPEND _lm_example_tests metro_overhead)

# simplify_peers (the peer benchmark's driver, also LAYERMESH_BUILD_PEER_BENCH): built here and
# smoke-tested on one small mesh: the C++ soup written by the test, simplified to 200 faces.
if(_lm_openmesh AND CGAL_FOUND AND NOT TARGET simplify_peers)
  find_package(Eigen3 3.1 QUIET NO_MODULE)
  include(CGAL_Eigen3_support OPTIONAL)
  if(TARGET CGAL::Eigen3_support)
    add_executable(simplify_peers "${CMAKE_CURRENT_SOURCE_DIR}/simplify_peers.cpp")
    set_target_properties(simplify_peers PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON CXX_EXTENSIONS OFF)
    target_compile_options(simplify_peers PRIVATE -O2)
    target_compile_definitions(simplify_peers PRIVATE _USE_MATH_DEFINES NDEBUG)
    target_link_libraries(simplify_peers PRIVATE CGAL::CGAL CGAL::Eigen3_support ${_lm_openmesh})
    add_test(NAME simplify_peers
      COMMAND "${CMAKE_COMMAND}" -DEXE=$<TARGET_FILE:simplify_peers> -DOUT=${CMAKE_CURRENT_BINARY_DIR}/simplify_peers_out
              -DMESH=${_lm_data_dir}/smpl_human_man.obj -P "${CMAKE_CURRENT_SOURCE_DIR}/simplify_peers_smoke.cmake")
    list(APPEND _lm_example_tests simplify_peers)
  elseif(LAYERMESH_REQUIRE_EXAMPLES)
    message(FATAL_ERROR "LAYERMESH_REQUIRE_EXAMPLES: simplify_peers needs Eigen 3 for CGAL (apt-get install libeigen3-dev)")
  endif()
endif()

if(_lm_example_tests)
  # 77: the data directory is missing and CI is unset.
  set_tests_properties(${_lm_example_tests} PROPERTIES LABELS "integration" TIMEOUT 1200 SKIP_RETURN_CODE 77)
endif()
