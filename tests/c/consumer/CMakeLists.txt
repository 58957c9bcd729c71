# A project consuming the installed libdsnet with find_package (.ci/check-install):
# demo_shared (dsnet::dsnet), demo_static (dsnet::dsnet_static), demo_cxx (dsnet.hpp, shared).
cmake_minimum_required(VERSION 3.16)
project(dsnet_consumer C CXX)
find_package(dsnet 0.1 REQUIRED)
message(STATUS "found dsnet ${dsnet_VERSION} in ${dsnet_DIR}")
add_executable(demo_shared demo.c)
target_link_libraries(demo_shared PRIVATE dsnet::dsnet m)
add_executable(demo_static demo.c)
target_link_libraries(demo_static PRIVATE dsnet::dsnet_static m)
add_executable(demo_cxx demo.cpp)
set_target_properties(demo_cxx PROPERTIES CXX_STANDARD 17 CXX_STANDARD_REQUIRED ON)
target_link_libraries(demo_cxx PRIVATE dsnet::dsnet)
