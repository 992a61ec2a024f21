# A downstream project: finds the installed layermesh and links it.
cmake_minimum_required(VERSION 3.16)
project(layermesh_consumer LANGUAGES C)
find_package(layermesh 0.1 REQUIRED)
add_executable(consumer main.c)
target_link_libraries(consumer PRIVATE layermesh::layermesh)
set_target_properties(consumer PROPERTIES BUILD_RPATH "${LAYERMESH_LIB_DIR}")
target_link_libraries(consumer PRIVATE m)
