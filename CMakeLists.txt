cmake_minimum_required(VERSION 3.25)
project(otter_dock VERSION 0.1.0 LANGUAGES CXX)

# ---- Options ---------------------------------------------------------------------------------
option(OTTER_NATIVE "Compile for the host's SIMD (-march=native)" ON)
option(OTTER_BUILD_TESTS "Build the GoogleTest suite" ON)
option(OTTER_BUILD_BENCH "Build the Google Benchmark suite" ON)
option(OTTER_WITH_TORCH "Build the LibTorch learner, otter_train and otter_eval" ON)
option(OTTER_DIST "Distributed training over LibTorch's c10d Gloo (needs libgloo-dev)" ON)
option(OTTER_PYTHON "Build the otter_dock Python module (pybind11; needs OTTER_WITH_TORCH)" ON)
option(OTTER_VEC_REPORT "Print GCC's vectorisation report for the dynamics kernel" OFF)
option(OTTER_FUZZ "Build the libFuzzer targets instead of the tools (clang; scripts/fuzz.sh)" OFF)
if(OTTER_FUZZ)
  # Every project file instrumented for coverage, with ASan and UBSan (a UB finding aborts).
  # The instrumentation keeps clang from vectorising the `omp simd` loops; that is expected here, so
  # its "loop not vectorized" warnings (-Wpass-failed) are off.
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer -g -Wno-pass-failed)
  add_link_options(-fsanitize=address,undefined)
endif()

# Sanitizers for the whole build (scripts/sanitize.sh): a comma-separated list of address and
# undefined, e.g. -DOTTER_SANITIZE=address,undefined. UBSan findings abort (-fno-sanitize-recover);
# float-cast-overflow (a float -> int conversion out of range, e.g. of a NaN angle) is added to
# "undefined" because GCC's -fsanitize=undefined leaves it out. The flags are also on the installed
# libraries' link interface, so a consumer of this build's package links the runtimes too.
set(OTTER_SANITIZE "" CACHE STRING "Sanitizers for every target: address, undefined or address,undefined (empty: none)")
set(OTTER_SANITIZE_FLAGS "")
if(OTTER_SANITIZE)
  if(OTTER_FUZZ)
    message(FATAL_ERROR "OTTER_SANITIZE and OTTER_FUZZ are exclusive (the fuzz build has ASan and UBSan already)")
  endif()
  string(REPLACE "," ";" _otter_san_list "${OTTER_SANITIZE}")
  list(REMOVE_DUPLICATES _otter_san_list)
  foreach(_san IN LISTS _otter_san_list)
    if(_san STREQUAL "address")
      list(APPEND OTTER_SANITIZE_FLAGS -fsanitize=address)
    elseif(_san STREQUAL "undefined")
      list(APPEND OTTER_SANITIZE_FLAGS -fsanitize=undefined,float-cast-overflow -fno-sanitize-recover=undefined,float-cast-overflow)
    else()
      message(FATAL_ERROR "OTTER_SANITIZE: unknown sanitizer '${_san}' in '${OTTER_SANITIZE}' "
                          "(a comma-separated list of: address, undefined)")
    endif()
  endforeach()
  list(APPEND OTTER_SANITIZE_FLAGS -fno-omit-frame-pointer)
  add_compile_options(${OTTER_SANITIZE_FLAGS})
  add_link_options(${OTTER_SANITIZE_FLAGS})
  # For the few tests whose subject is the Release build itself (its recorded float bits, the
  # libraries an exported example links): they say what they check instead in this build.
  add_compile_definitions(OTTER_SANITIZED_BUILD=1)
  message(STATUS "otter-dock: sanitizers ${OTTER_SANITIZE} (${OTTER_SANITIZE_FLAGS})")
endif()

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

# Where the shared/ folder lives (reference trajectories, docs): -DOTTER_SHARED_DIR=..., else the
# OTTER_SHARED_DIR environment variable, else ../shared beside this tree, else ../shared beside the
# local repository this tree was cloned from (a clone made elsewhere, e.g. in /tmp). Without its
# reference/otter, the reference tests use the in-tree subset in tests/data (OTTER_TEST_DATA_DIR).
if(NOT OTTER_SHARED_DIR)
  set(_otter_shared "${CMAKE_CURRENT_SOURCE_DIR}/../shared")
  if(DEFINED ENV{OTTER_SHARED_DIR})
    set(_otter_shared "$ENV{OTTER_SHARED_DIR}")
  elseif(NOT IS_DIRECTORY "${_otter_shared}")
    find_package(Git QUIET)
    if(GIT_FOUND)
      execute_process(COMMAND "${GIT_EXECUTABLE}" -C "${CMAKE_CURRENT_SOURCE_DIR}" config --get remote.origin.url
                      OUTPUT_VARIABLE _otter_origin OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
      string(REGEX REPLACE "^file://" "" _otter_origin "${_otter_origin}")
      if(_otter_origin AND IS_DIRECTORY "${_otter_origin}/../shared")
        get_filename_component(_otter_shared "${_otter_origin}/../shared" ABSOLUTE)
      endif()
    endif()
  endif()
  set(OTTER_SHARED_DIR "${_otter_shared}" CACHE PATH "Path to the shared/ folder" FORCE)
endif()
set(OTTER_TEST_DATA_DIR "${CMAKE_CURRENT_SOURCE_DIR}/tests/data")
message(STATUS "otter-dock: shared folder ${OTTER_SHARED_DIR}")
if(NOT IS_DIRECTORY "${OTTER_SHARED_DIR}/reference/otter")
  message(STATUS "otter-dock: no ${OTTER_SHARED_DIR}/reference/otter: the reference tests use the "
                 "in-tree subset in ${OTTER_TEST_DATA_DIR}/reference/otter (set -DOTTER_SHARED_DIR or "
                 "the OTTER_SHARED_DIR environment variable for the full set)")
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenMP REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3.10 REQUIRED)  # the evaluator's summary.json
find_package(PkgConfig REQUIRED)
include(GNUInstallDirs)
pkg_check_modules(TOMLPP REQUIRED IMPORTED_TARGET tomlplusplus)

# Common compile options for project targets. No -ffast-math: results must be reproducible and
# NaN checks must work. FMA contraction is allowed (same code path for every vessel, so it does not
# break determinism). -fno-trapping-math changes no result (the project never reads or traps FP
# exception flags); it lets GCC evaluate both arms of a float select in the lane loops. Without it,
# only AVX-512's masked instructions could if-convert them, and on AVX2 machines the env step's lane
# loops stayed scalar: 3.5 M instead of ~30 M env-steps/s (docs/performance.md).
add_library(otter_options INTERFACE)
target_compile_options(otter_options INTERFACE -Wall -Wextra -Wno-unused-parameter $<$<CXX_COMPILER_ID:GNU>:-Wno-maybe-uninitialized>
                       $<$<CXX_COMPILER_ID:Clang>:-Wno-bitwise-instead-of-logical> -ffp-contract=fast
                       -fno-trapping-math
                       $<$<BOOL:${OTTER_NATIVE}>:-march=native>)
# The tree's paths (OTTER_SOURCE_DIR, OTTER_SHARED_DIR, OTTER_BUILD_DIR, OTTER_TEST_DATA_DIR) come from a
# generated header, "otter_paths.hpp", not from -D flags: path-free compile lines let ccache share
# objects between checkouts.
configure_file(cmake/otter_paths.hpp.in ${CMAKE_BINARY_DIR}/generated/otter_paths.hpp @ONLY)
target_include_directories(otter_options INTERFACE $<BUILD_INTERFACE:${CMAKE_BINARY_DIR}/generated>)

# ---- Core simulation library (no LibTorch) ---------------------------------------------------
file(GLOB OTTER_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp ${CMAKE_CURRENT_SOURCE_DIR}/src/eval/*.cpp)
add_library(otter_core STATIC ${OTTER_CORE_SOURCES})
target_include_directories(otter_core PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>
                                             $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}>)
# toml++ and nlohmann-json are used by the sources only (no public header includes them).
target_link_libraries(otter_core PUBLIC Eigen3::Eigen OpenMP::OpenMP_CXX
                      PRIVATE otter_options PkgConfig::TOMLPP nlohmann_json::nlohmann_json)
# The public headers hold Eigen fixed-size members whose alignment depends on the SIMD flags, so
# every user of the library must compile with the same ones (also projects using the package).
target_compile_options(otter_core PUBLIC $<$<BOOL:${OTTER_NATIVE}>:-march=native>)
set_target_properties(otter_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
if(OTTER_SANITIZE_FLAGS)
  target_link_options(otter_core INTERFACE ${OTTER_SANITIZE_FLAGS})
endif()
if(OTTER_VEC_REPORT)
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/src/dynamics.cpp PROPERTIES
                              COMPILE_OPTIONS "-fopt-info-vec-optimized")
endif()

# tools/otter_soak: the adversarial soak of the batched env (scripts/soak.sh).
add_executable(otter_soak tools/otter_soak.cpp)
target_link_libraries(otter_soak PRIVATE otter_core otter_options CLI11::CLI11)

if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/tools/otter_rollout.cpp)
  add_executable(otter_rollout tools/otter_rollout.cpp)
  target_link_libraries(otter_rollout PRIVATE otter_core otter_options CLI11::CLI11)
endif()

# ---- Exported policies on the boat (no LibTorch, Eigen or OpenMP): embedded/ -----------------
# otter_policy: otter_policy.{h,cpp} run an exported policy (docs/export.md), C++17 and its
# standard library only; otter_policy_writer.{h,cpp} write such policies (otter_export).
add_library(otter_policy STATIC embedded/otter_policy.cpp embedded/otter_policy_writer.cpp)
target_include_directories(otter_policy PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/embedded>
                                               $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/otter_policy>)
target_link_libraries(otter_policy PRIVATE otter_options)
set_target_properties(otter_policy PROPERTIES POSITION_INDEPENDENT_CODE ON)
if(OTTER_SANITIZE_FLAGS)
  target_link_options(otter_policy INTERFACE ${OTTER_SANITIZE_FLAGS})
endif()
# The example control loop links the embedded library and nothing else.
add_executable(control_loop examples/embedded/control_loop.cpp)
target_link_libraries(control_loop PRIVATE otter_policy otter_options)

# ---- Learner (LibTorch) ----------------------------------------------------------------------
if(OTTER_WITH_TORCH)
  find_package(Torch REQUIRED)
  file(GLOB OTTER_RL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/train/lib/*.cpp)
  if(NOT OTTER_RL_SOURCES)
    set(OTTER_WITH_TORCH OFF)
  endif()
endif()
if(OTTER_WITH_TORCH)
  add_library(otter_rl STATIC ${OTTER_RL_SOURCES})
  target_include_directories(otter_rl PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/train/include)
  target_link_libraries(otter_rl PUBLIC otter_core otter_policy ${TORCH_LIBRARIES} PRIVATE otter_options)
  # Distributed training (train/lib/dist.cpp): LibTorch's c10d TCPStore and ProcessGroupGloo are
  # in libtorch_cpu; their headers need Gloo's (Debian: libgloo-dev). Without them the rest builds
  # and otter_train refuses WORLD_SIZE > 1.
  if(OTTER_DIST)
    include(CheckIncludeFileCXX)
    check_include_file_cxx(gloo/algorithm.h OTTER_HAVE_GLOO_HEADERS)
    if(OTTER_HAVE_GLOO_HEADERS)
      set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/train/lib/dist.cpp PROPERTIES
        COMPILE_DEFINITIONS "OTTER_HAVE_GLOO;USE_C10D_GLOO")
      target_compile_definitions(otter_rl PUBLIC OTTER_HAVE_GLOO)
      message(STATUS "otter-dock: distributed training over c10d Gloo: ON")
    else()
      message(WARNING "otter-dock: Gloo headers (gloo/algorithm.h) not found: distributed training is OFF "
                      "(otter_train runs single-process only). Install them with: apt-get install -y libgloo-dev")
    endif()
  else()
    message(STATUS "otter-dock: distributed training OFF (OTTER_DIST=OFF)")
  endif()
  set_target_properties(otter_rl PROPERTIES POSITION_INDEPENDENT_CODE ON)  # linked into the Python module

  # tools/otter_ckpt: checks that checkpoints load for --resume, prints digests (kill_test.sh).
  add_executable(otter_ckpt tools/otter_ckpt.cpp)
  target_link_libraries(otter_ckpt PRIVATE otter_rl otter_options CLI11::CLI11)
  foreach(tool otter_train otter_eval otter_export)
    if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/train/${tool}.cpp)
      add_executable(${tool} train/${tool}.cpp)
      target_link_libraries(${tool} PRIVATE otter_rl otter_options CLI11::CLI11)
    endif()
  endforeach()
  # otter_export writes the inference library's sources beside a policy: they are compiled into it
  # (cmake/embedded_sources.cpp.in; editing them re-runs CMake).
  file(READ ${CMAKE_CURRENT_SOURCE_DIR}/embedded/otter_policy.h OTTER_POLICY_H_TEXT)
  file(READ ${CMAKE_CURRENT_SOURCE_DIR}/embedded/otter_policy.cpp OTTER_POLICY_CPP_TEXT)
  configure_file(cmake/embedded_sources.cpp.in ${CMAKE_BINARY_DIR}/generated/otter_policy_sources.cpp @ONLY)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS
               ${CMAKE_CURRENT_SOURCE_DIR}/embedded/otter_policy.h ${CMAKE_CURRENT_SOURCE_DIR}/embedded/otter_policy.cpp)
  target_sources(otter_export PRIVATE ${CMAKE_BINARY_DIR}/generated/otter_policy_sources.cpp)

  # models/case3_dvl.pt exported at build time into build/generated/policy/: the example loop with
  # the policy compiled in from its header (control_loop_case3_dvl), the export tests and
  # bench_policy use it.
  set(OTTER_GENERATED_POLICY_DIR ${CMAKE_BINARY_DIR}/generated/policy)
  set(OTTER_GENERATED_POLICY OFF)
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/models/case3_dvl.pt)
    add_custom_command(OUTPUT ${OTTER_GENERATED_POLICY_DIR}/case3_dvl.h ${OTTER_GENERATED_POLICY_DIR}/case3_dvl.bin
                       COMMAND otter_export --policy ${CMAKE_CURRENT_SOURCE_DIR}/models/case3_dvl.pt
                               --out ${OTTER_GENERATED_POLICY_DIR} --no-sources --check 1024
                       DEPENDS otter_export ${CMAKE_CURRENT_SOURCE_DIR}/models/case3_dvl.pt
                       COMMENT "Exporting models/case3_dvl.pt into ${OTTER_GENERATED_POLICY_DIR}")
    add_custom_target(otter_generated_policy ALL
                      DEPENDS ${OTTER_GENERATED_POLICY_DIR}/case3_dvl.h ${OTTER_GENERATED_POLICY_DIR}/case3_dvl.bin)
    add_executable(control_loop_case3_dvl examples/embedded/control_loop.cpp)
    target_compile_definitions(control_loop_case3_dvl PRIVATE OTTER_POLICY_HEADER="case3_dvl.h"
                               OTTER_POLICY_NAMESPACE=case3_dvl)
    target_include_directories(control_loop_case3_dvl PRIVATE ${OTTER_GENERATED_POLICY_DIR})
    target_link_libraries(control_loop_case3_dvl PRIVATE otter_policy otter_options)
    add_dependencies(control_loop_case3_dvl otter_generated_policy)
    set(OTTER_GENERATED_POLICY ON)
  endif()
  # The headline throughput command (not a Google Benchmark suite; built with or without the bench).
  add_executable(otter_bench bench/otter_bench.cpp)
  target_link_libraries(otter_bench PRIVATE otter_rl otter_options CLI11::CLI11)
  target_include_directories(otter_bench PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/bench)  # aos_env.hpp (--baseline)
endif()

# ---- Python module otter_dock (build/python/otter_dock; PYTHONPATH=build/python) -------------
# Built for Debian's /usr/bin/python3, where python3-numpy and python3-pytest live.
set(OTTER_PYTHON_BUILT OFF)
if(OTTER_PYTHON AND OTTER_WITH_TORCH)
  if(NOT Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
    set(Python3_EXECUTABLE /usr/bin/python3)
  endif()
  find_package(Python3 COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG QUIET)
  if(Python3_FOUND AND pybind11_FOUND)
    set(OTTER_PY_DIR ${CMAKE_BINARY_DIR}/python/otter_dock)
    pybind11_add_module(otter_dock_core MODULE python/module.cpp)
    set_target_properties(otter_dock_core PROPERTIES OUTPUT_NAME _core LIBRARY_OUTPUT_DIRECTORY ${OTTER_PY_DIR})
    target_link_libraries(otter_dock_core PRIVATE otter_rl otter_options)
    configure_file(python/otter_dock/__init__.py ${OTTER_PY_DIR}/__init__.py COPYONLY)
    file(WRITE ${OTTER_PY_DIR}/_build_info.py
         "# Written by CMake: where this build's sources are.\nSOURCE_DIR = \"${CMAKE_CURRENT_SOURCE_DIR}\"\n"
         "CONFIG_DIR = \"${CMAKE_CURRENT_SOURCE_DIR}/configs\"\n")
    set(OTTER_PYTHON_BUILT ON)
  else()
    message(STATUS "otter_dock Python module not built: needs python3-dev and pybind11-dev (scripts/setup.sh)")
  endif()
endif()

# ---- Tests: one executable per tests/test_*.cpp (tests/rl/ need LibTorch) --------------------
if(OTTER_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  file(GLOB OTTER_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.cpp)
  if(OTTER_WITH_TORCH)
    file(GLOB OTTER_RL_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/rl/test_*.cpp)
    list(APPEND OTTER_TESTS ${OTTER_RL_TESTS})
  endif()
  foreach(src ${OTTER_TESTS})
    get_filename_component(name ${src} NAME_WE)
    add_executable(${name} ${src})
    target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    if(name STREQUAL "test_aos_env")  # checks the benchmark's AoS baseline (bench/aos_env.hpp)
      target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/bench)
    endif()
    if(name STREQUAL "test_dist")  # starts otter_train ranks, checks their checkpoint with otter_ckpt
      add_dependencies(${name} otter_train otter_ckpt)
    endif()
    if(name STREQUAL "test_otter_policy")
      target_link_libraries(${name} PRIVATE otter_policy)
    endif()
    if(name STREQUAL "test_otter_export_cli")  # builds an export directory with a plain compiler
      target_compile_definitions(${name} PRIVATE OTTER_CXX_COMPILER="${CMAKE_CXX_COMPILER}")
      add_dependencies(${name} otter_export control_loop)
    endif()
    if(name STREQUAL "test_export" AND OTTER_GENERATED_POLICY)  # reads the build-time export's header
      target_include_directories(${name} PRIVATE ${OTTER_GENERATED_POLICY_DIR})
      target_compile_definitions(${name} PRIVATE OTTER_GENERATED_POLICY_DIR="${OTTER_GENERATED_POLICY_DIR}")
      add_dependencies(${name} otter_generated_policy)
    endif()
    target_link_libraries(${name} PRIVATE otter_core otter_options GTest::gtest_main nlohmann_json::nlohmann_json
                          PkgConfig::TOMLPP)
    if(src MATCHES "/tests/rl/")
      target_link_libraries(${name} PRIVATE otter_rl)
    endif()
    gtest_discover_tests(${name} DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 900)
  endforeach()
  # The fused MLP kernels (train/lib/fused_mlp.cpp) built for AVX2 and for plain x86-64 besides the
  # build's own target, each checked against a double-precision reference (no LibTorch needed).
  if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
    foreach(isa avx2 generic)
      set(name test_fused_mlp_${isa})
      add_executable(${name} tests/isa/test_fused_mlp_isa.cpp train/lib/fused_mlp.cpp)
      target_include_directories(${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/train/include)
      if(isa STREQUAL "avx2")
        target_compile_options(${name} PRIVATE -march=haswell)
      else()
        target_compile_options(${name} PRIVATE -march=x86-64)
      endif()
      target_compile_options(${name} PRIVATE -ffp-contract=fast -fno-trapping-math -Wall -Wextra)
      target_compile_definitions(${name} PRIVATE OTTER_EXPECT_ISA="${isa}")
      target_link_libraries(${name} PRIVATE Eigen3::Eigen GTest::gtest_main)
      gtest_discover_tests(${name} TEST_PREFIX "${isa}." DISCOVERY_TIMEOUT 120 PROPERTIES TIMEOUT 300)
    endforeach()
  endif()
  # The embedded library needs nothing but the C++17 standard library, without exceptions or RTTI.
  add_test(NAME embedded.standalone_compile
           COMMAND ${CMAKE_CXX_COMPILER} -std=c++17 -fno-exceptions -fno-rtti -Wall -Wextra -Wpedantic -Werror
                   -fsyntax-only ${CMAKE_CURRENT_SOURCE_DIR}/embedded/otter_policy.cpp)
  # Reliability (docs/reliability.md), CI's short budgets: the adversarial soak of the env for 1e6
  # env steps and 10 SIGKILLs of otter_train (scripts/soak.sh and scripts/kill_test.sh run more).
  add_test(NAME reliability.soak COMMAND otter_soak --steps 1000000)
  set_tests_properties(reliability.soak PROPERTIES LABELS reliability TIMEOUT 900)
  if(OTTER_WITH_TORCH)
    add_test(NAME reliability.kill_test COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/scripts/kill_test.sh --kills 10
                                                --iterations 12)
    set_tests_properties(reliability.kill_test PROPERTIES LABELS reliability TIMEOUT 900
                         ENVIRONMENT "BUILD_DIR=${CMAKE_BINARY_DIR}")
  endif()
  if(OTTER_PYTHON_BUILT)
    # The Python module's tests (pytest, Debian python3-pytest), one ctest entry.
    add_test(NAME python.otter_dock COMMAND ${Python3_EXECUTABLE} -m pytest -q -p no:cacheprovider
             ${CMAKE_CURRENT_SOURCE_DIR}/tests/python)
    set_tests_properties(python.otter_dock PROPERTIES TIMEOUT 900
                         ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;OTTER_BUILD_DIR=${CMAKE_BINARY_DIR}")
  endif()
  # The results tools (tools/seed_table.py: the per-seed records and the shipping choice;
  # tools/plot_training.py: the learner comparison table) and a
  # smoke run of scripts/reproduce.sh (SMOKE_STEPS: the recipe with a tiny budget), pytest.
  if(EXISTS /usr/bin/python3)
    add_test(NAME tools.results COMMAND /usr/bin/python3 -m pytest -q -p no:cacheprovider
             ${CMAKE_CURRENT_SOURCE_DIR}/tests/tools)
    if(OTTER_WITH_TORCH)
      # OTTER_SANITIZE: the sanitizer build's list (empty otherwise), so that the longest smoke run
      # (the seven phases of case3_robust, about 10 min under ASan) runs in the normal build only.
      set_tests_properties(tools.results PROPERTIES TIMEOUT 900
                           ENVIRONMENT "OTTER_BUILD_DIR=${CMAKE_BINARY_DIR};OTTER_SANITIZE=${OTTER_SANITIZE}")
    endif()
  endif()
endif()

# ---- Fuzz targets (fuzz/fuzz_*.cpp) -------------------------------------------------------------
# With clang and -DOTTER_FUZZ=ON (scripts/fuzz.sh): libFuzzer binaries with ASan and UBSan.
# Otherwise, with the tests: replay_<target> programs that run the committed corpus and regression
# inputs under ctest (fuzz.replay.<target>), so every input once found stays checked by CI.
file(GLOB OTTER_FUZZ_TARGETS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/fuzz_*.cpp)
if(OTTER_FUZZ OR OTTER_BUILD_TESTS)
  foreach(src ${OTTER_FUZZ_TARGETS})
    get_filename_component(name ${src} NAME_WE)
    if(name STREQUAL "fuzz_checkpoint" AND NOT OTTER_WITH_TORCH)
      continue()
    endif()
    if(OTTER_FUZZ)
      set(exe ${name})
      add_executable(${exe} ${src})
      target_link_options(${exe} PRIVATE -fsanitize=fuzzer)
    else()
      set(exe replay_${name})
      add_executable(${exe} ${src} fuzz/replay_main.cpp)
    endif()
    target_link_libraries(${exe} PRIVATE otter_core otter_options)
    if(name STREQUAL "fuzz_checkpoint")
      target_link_libraries(${exe} PRIVATE otter_rl)
    endif()
    if(NOT OTTER_FUZZ)
      # Seed corpora: fuzz/corpus/<target>, plus the tree's own files of that format.
      set(inputs ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/corpus/${name})
      if(name STREQUAL "fuzz_config")
        list(APPEND inputs ${CMAKE_CURRENT_SOURCE_DIR}/configs)
      endif()
      if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/regressions/${name})
        list(APPEND inputs ${CMAKE_CURRENT_SOURCE_DIR}/fuzz/regressions/${name})
      endif()
      add_test(NAME fuzz.replay.${name} COMMAND ${exe} ${inputs})
      set_tests_properties(fuzz.replay.${name} PROPERTIES TIMEOUT 300)
    endif()
  endforeach()
  if(OTTER_WITH_TORCH AND NOT OTTER_FUZZ)
    add_executable(otter_fuzz_seeds fuzz/make_seeds.cpp)
    target_link_libraries(otter_fuzz_seeds PRIVATE otter_rl otter_options)
  endif()
endif()
if(OTTER_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "OTTER_FUZZ needs clang (CXX=clang++; scripts/fuzz.sh sets it)")
  endif()
endif()

# ---- Benchmarks ------------------------------------------------------------------------------
if(OTTER_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  file(GLOB OTTER_BENCHES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench/bench_*.cpp)
  foreach(src ${OTTER_BENCHES})
    get_filename_component(name ${src} NAME_WE)
    if(src MATCHES "bench_(train|ppo|learner)" AND NOT OTTER_WITH_TORCH)
      continue()
    endif()
    add_executable(${name} ${src})
    if(name STREQUAL "bench_policy")  # the exported policy alone, as on the boat
      target_link_libraries(${name} PRIVATE otter_policy otter_options benchmark::benchmark)
      if(OTTER_GENERATED_POLICY)
        target_include_directories(${name} PRIVATE ${OTTER_GENERATED_POLICY_DIR})
        target_compile_definitions(${name} PRIVATE OTTER_POLICY_HEADER="case3_dvl.h" OTTER_POLICY_NAMESPACE=case3_dvl)
        add_dependencies(${name} otter_generated_policy)
      endif()
      continue()
    endif()
    target_link_libraries(${name} PRIVATE otter_core otter_options benchmark::benchmark)
    if(src MATCHES "bench_(train|ppo|learner)")
      target_link_libraries(${name} PRIVATE otter_rl)
    endif()
  endforeach()
endif()

# ---- CMake package: cmake --install installs otter_core as OtterDock::core ---------------------
# Headers (include/otter), the static library, the case files (share/otter-dock/configs) and
# lib/cmake/OtterDock; another project does find_package(OtterDock REQUIRED) and links
# OtterDock::core (examples/cpp_consumer). The exported-policy library is OtterDock::policy
# (include/otter_policy/, needs nothing else). The libraries are compiled for this build's CPU
# (OTTER_NATIVE).
include(CMakePackageConfigHelpers)
set(OTTER_CMAKE_DIR ${CMAKE_INSTALL_LIBDIR}/cmake/OtterDock)
set_target_properties(otter_core PROPERTIES EXPORT_NAME core)
set_target_properties(otter_policy PROPERTIES EXPORT_NAME policy)
install(TARGETS otter_core otter_options otter_policy EXPORT OtterDockTargets
        ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} INCLUDES DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(DIRECTORY include/otter DESTINATION ${CMAKE_INSTALL_INCLUDEDIR})
install(FILES embedded/otter_policy.h embedded/otter_policy_writer.h DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/otter_policy)
install(DIRECTORY configs/ DESTINATION ${CMAKE_INSTALL_DATADIR}/otter-dock/configs FILES_MATCHING PATTERN "*.toml")
install(EXPORT OtterDockTargets NAMESPACE OtterDock:: DESTINATION ${OTTER_CMAKE_DIR})
configure_package_config_file(cmake/OtterDockConfig.cmake.in ${CMAKE_BINARY_DIR}/OtterDockConfig.cmake
                              INSTALL_DESTINATION ${OTTER_CMAKE_DIR} PATH_VARS CMAKE_INSTALL_DATADIR)
write_basic_package_version_file(${CMAKE_BINARY_DIR}/OtterDockConfigVersion.cmake
                                 VERSION ${PROJECT_VERSION} COMPATIBILITY SameMinorVersion)
install(FILES ${CMAKE_BINARY_DIR}/OtterDockConfig.cmake ${CMAKE_BINARY_DIR}/OtterDockConfigVersion.cmake
        DESTINATION ${OTTER_CMAKE_DIR})
if(OTTER_BUILD_TESTS)
  # Install into a scratch prefix, build examples/cpp_consumer against it and run it.
  add_test(NAME package.cpp_consumer
           COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/tests/package/consumer_test.sh ${CMAKE_BINARY_DIR}
                   ${CMAKE_CURRENT_SOURCE_DIR})
  set_tests_properties(package.cpp_consumer PROPERTIES TIMEOUT 900)
endif()
