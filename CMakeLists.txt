cmake_minimum_required(VERSION 3.25)
project(landmarc VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE RelWithDebInfo CACHE STRING "Build type" FORCE)
endif()

# The locator's distance loops vectorise well; binaries built here run here.
# Turn off for images that must run on other processors.
option(LANDMARC_NATIVE "Optimise for the build machine's processor" ON)
option(LANDMARC_BUILD_TESTS "Build tests and benchmarks" ON)

# Several build folders (Release, sanitizers, worktrees) compile the same
# sources; ccache, when installed, lets them share the work.
find_program(LANDMARC_CCACHE ccache)
if(LANDMARC_CCACHE AND NOT CMAKE_CXX_COMPILER_LAUNCHER)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${LANDMARC_CCACHE})
endif()

find_package(fastcdr REQUIRED)
find_package(fastrtps 2.9 REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(Protobuf REQUIRED)
find_package(spdlog REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)
find_package(OpenSSL REQUIRED)

# Warnings apply to our own code only, not to generated sources.
add_library(landmarc_warnings INTERFACE)
target_compile_options(landmarc_warnings INTERFACE -Wall -Wextra -Wpedantic)
# Applied to every target alike: Eigen's alignment depends on the ISA, so
# mixing flags across objects would break its ABI.
if(LANDMARC_NATIVE)
  add_compile_options(-march=native)
  # GCC 12 raises a false -Wmaybe-uninitialized inside Eigen's AVX-512
  # reductions and matrix kernels (avx512fintrin.h) wherever they inline.
  if(CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    add_compile_options(-Wno-maybe-uninitialized)
  endif()
endif()

# Sanitizer builds (deploy/test.sh --sanitize address|thread), every target
# alike: "address" is AddressSanitizer + UndefinedBehaviorSanitizer, with
# float-cast-overflow (not part of -fsanitize=undefined) where the compiler
# has it; "thread" is ThreadSanitizer. Any report fails the program.
set(LANDMARC_SANITIZE "" CACHE STRING "Sanitizer build: address (ASan+UBSan) or thread (TSan)")
set_property(CACHE LANDMARC_SANITIZE PROPERTY STRINGS "" address thread)
# libFuzzer targets under tests/fuzz (clang only; deploy/test.sh --fuzz).
option(LANDMARC_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
set(_landmarc_sanitize_flags "")
if(LANDMARC_SANITIZE STREQUAL "address")
  set(_landmarc_sanitize_flags -fsanitize=address,undefined -fno-sanitize-recover=all)
  include(CheckCXXCompilerFlag)
  set(CMAKE_REQUIRED_LINK_OPTIONS -fsanitize=float-cast-overflow)
  check_cxx_compiler_flag(-fsanitize=float-cast-overflow LANDMARC_HAVE_FLOAT_CAST_OVERFLOW)
  unset(CMAKE_REQUIRED_LINK_OPTIONS)
  if(LANDMARC_HAVE_FLOAT_CAST_OVERFLOW)
    list(APPEND _landmarc_sanitize_flags -fsanitize=float-cast-overflow)
  endif()
elseif(LANDMARC_SANITIZE STREQUAL "thread")
  set(_landmarc_sanitize_flags -fsanitize=thread)
elseif(NOT LANDMARC_SANITIZE STREQUAL "")
  message(FATAL_ERROR "LANDMARC_SANITIZE: '${LANDMARC_SANITIZE}' is neither address nor thread")
endif()
if(LANDMARC_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "LANDMARC_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  if(LANDMARC_SANITIZE STREQUAL "thread")
    message(FATAL_ERROR "LANDMARC_FUZZ runs under AddressSanitizer: not with LANDMARC_SANITIZE=thread")
  endif()
  # Coverage for the fuzzer in every library, the drivers added by the fuzz
  # targets only, so the same build also runs the unit and integration tests
  # under ASan + UBSan (deploy/test.sh --sanitize address).
  set(_landmarc_sanitize_flags -fsanitize=fuzzer-no-link,address,undefined
      -fno-sanitize-recover=all -fsanitize=float-cast-overflow)
endif()
if(_landmarc_sanitize_flags)
  add_compile_options(${_landmarc_sanitize_flags} -fno-omit-frame-pointer)
  add_link_options(${_landmarc_sanitize_flags})
endif()

add_subdirectory(idl)
add_subdirectory(common)
add_subdirectory(services)
add_subdirectory(tools)

if(LANDMARC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
