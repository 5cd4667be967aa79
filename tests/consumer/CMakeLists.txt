# A lab's capture software in miniature: finds the installed package and links it statically.
cmake_minimum_required(VERSION 3.22)
project(SphereConsumer LANGUAGES CXX)
find_package(SphereTracker 0.1 REQUIRED)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE SphereTracker::core)
