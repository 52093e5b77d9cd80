cmake_minimum_required(VERSION 3.18)
project(tapsuite_edmd LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# Bitwise reproducibility: no -ffast-math, no FMA contraction that would differ between builds.
set(EDMD_FLAGS -O3 -ffp-contract=off -fno-math-errno)
# The engine is linked statically into the module: hidden symbols let the hot calls inline
# instead of going through the PLT.
set(EDMD_LIB_FLAGS -fvisibility=hidden -fvisibility-inlines-hidden -fno-semantic-interposition)

# The engine is a plain C++ library: it builds and its C++ tests run without Python.
add_library(edmd_engine STATIC edmd/src/engine.cpp edmd/src/neighbours.cpp edmd/src/restitution.cpp edmd/src/sleep.cpp edmd/src/calendar.cpp edmd/src/insertion.cpp)
target_include_directories(edmd_engine PUBLIC edmd/src)
target_compile_options(edmd_engine PRIVATE ${EDMD_FLAGS} ${EDMD_LIB_FLAGS})
set_target_properties(edmd_engine PROPERTIES POSITION_INDEPENDENT_CODE ON)

option(EDMD_CXX_TESTS "build the C++ engine tests" OFF)
if(EDMD_CXX_TESTS)
  enable_testing()
  add_executable(edmd_cxx_tests edmd/src/tests/test_engine.cpp)
  target_link_libraries(edmd_cxx_tests PRIVATE edmd_engine)
  add_test(NAME edmd_cxx_tests COMMAND edmd_cxx_tests)
endif()

if(SKBUILD)
  find_package(Python 3.10 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(nanobind CONFIG REQUIRED)
  nanobind_add_module(_core NB_STATIC edmd/src/bind.cpp)
  target_link_libraries(_core PRIVATE edmd_engine)
  target_compile_options(_core PRIVATE ${EDMD_FLAGS})
  install(TARGETS _core LIBRARY DESTINATION edmd)
  # LAMMPS input templates are data the validation package reads at run time
  install(DIRECTORY lammps_inputs/ DESTINATION validation/lammps_inputs)
  # the shipped scenes, found by `tapsuite demo` in a non-editable install
  install(DIRECTORY scenes/ DESTINATION tapsuite/scenes FILES_MATCHING PATTERN "*.toml")
endif()
