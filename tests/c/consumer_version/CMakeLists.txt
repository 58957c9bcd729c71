# find_package with the version given as -DWANT=...: configures only if the installed libdsnet
# meets it (.ci/check-install expects 0.1 and 0 to pass, 1.0, 0.99 and 1 to fail).
cmake_minimum_required(VERSION 3.16)
project(dsnet_version_check NONE)
find_package(dsnet ${WANT} REQUIRED)
message(STATUS "found dsnet ${dsnet_VERSION} for ${WANT}")
