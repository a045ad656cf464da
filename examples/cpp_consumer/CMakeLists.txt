# A project outside otter-dock that uses its installed package:
#   cmake -S examples/cpp_consumer -B build-consumer -DCMAKE_PREFIX_PATH=<otter-dock install prefix>
cmake_minimum_required(VERSION 3.16)
project(otter_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(OtterDock 0.1 REQUIRED)
add_executable(random_rollout random_rollout.cpp)
target_link_libraries(random_rollout PRIVATE OtterDock::core)
target_compile_definitions(random_rollout PRIVATE OTTER_CONFIG_DIR="${OtterDock_CONFIG_DIR}")
# An exported policy on its own: OtterDock::policy needs nothing but the C++ standard library.
add_executable(policy_tick policy_tick.cpp)
target_link_libraries(policy_tick PRIVATE OtterDock::policy)
