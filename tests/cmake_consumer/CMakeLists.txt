# A downstream project that uses the INSTALLED layermesh package, never this source tree.
# scripts/cmake_check.sh configures it with -DCMAKE_PREFIX_PATH=<install prefix>; pass
# -DLAYERMESH_USE_STATIC=ON to link the static library.
cmake_minimum_required(VERSION 3.16)
project(layermesh_consumer LANGUAGES C)

find_package(layermesh 0.1 REQUIRED)
message(STATUS "layermesh ${layermesh_VERSION} from ${layermesh_DIR} (include ${LAYERMESH_INCLUDE_DIR})")

add_executable(consumer main.c)
set_target_properties(consumer PROPERTIES C_STANDARD 99 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
if(NOT MSVC)
  target_compile_options(consumer PRIVATE -Wall -Wextra -Wpedantic -Werror)
endif()
target_link_libraries(consumer PRIVATE layermesh::layermesh)

enable_testing()
add_test(NAME consumer COMMAND consumer)
