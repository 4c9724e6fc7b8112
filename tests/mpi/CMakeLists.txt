# tests/mpi: several ranks under Open MPI's mpirun on this machine (label mpi): the process
# group (comm_mpi_test.cc) and data-parallel `rold train` (train_mpi_test.py). Loopback only,
# oversubscribed (2 cores); as root, Open MPI needs OMPI_ALLOW_RUN_AS_ROOT(_CONFIRM).
# Not registered, with a status line, when rold is built without MPI or mpirun is not Open MPI's.
if(NOT ROLD_HAVE_MPI)
  message(STATUS "tests/mpi: rold is built without MPI: the mpi tests are not registered")
  return()
endif()
if(NOT MPIEXEC_EXECUTABLE)
  message(STATUS "tests/mpi: no mpirun found: the mpi tests are not registered")
  return()
endif()
execute_process(COMMAND ${MPIEXEC_EXECUTABLE} --version OUTPUT_VARIABLE mpirun_version ERROR_QUIET)
if(NOT mpirun_version MATCHES "Open MPI|OpenRTE|open-mpi.org")
  message(STATUS "tests/mpi: ${MPIEXEC_EXECUTABLE} is not Open MPI's: the mpi tests are not registered")
  return()
endif()

set(ROLD_MPIRUN ${MPIEXEC_EXECUTABLE} --oversubscribe --mca btl self,vader,tcp --mca btl_tcp_if_include lo
    --mca oob_tcp_if_include lo)
set(ROLD_MPI_ENV OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 OMPI_MCA_rmaps_base_oversubscribe=1)

add_executable(comm_mpi_test comm_mpi_test.cc)
target_link_libraries(comm_mpi_test PRIVATE rold_options rold_shards GTest::gtest GTest::gtest_main)
foreach(np 2 3)
  add_test(NAME mpi.comm.np${np}
           COMMAND ${ROLD_MPIRUN} -np ${np} -x ROLD_TEST_RANKS=${np} $<TARGET_FILE:comm_mpi_test>)
  set_tests_properties(mpi.comm.np${np} PROPERTIES LABELS mpi TIMEOUT 120 ENVIRONMENT "${ROLD_MPI_ENV}")
endforeach()

# Partitioned `rold ingest` (ingest_mpi_test.py): -np 1, 2, 3 against one process on the
# simulated corpus, and SIGKILL of one rank, then the same command.
if(Python3_EXECUTABLE)
  string(REPLACE ";" " " rold_mpirun_text "${ROLD_MPIRUN}")
  set(ROLD_INGEST_MPI_DRIVER ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/ingest_mpi_test.py
      --rold $<TARGET_FILE:rold> --work ${CMAKE_CURRENT_BINARY_DIR}/ingest-work --mpirun "${rold_mpirun_text}")
  add_test(NAME mpi.ingest_fixture COMMAND ${ROLD_INGEST_MPI_DRIVER} --make-fixture)
  set_tests_properties(mpi.ingest_fixture PROPERTIES LABELS mpi FIXTURES_SETUP rold_ingest_mpi TIMEOUT 600)
  foreach(case ranks_give_the_one_process_shard_set killed_rank_fails_the_job_and_the_same_command_resumes)
    add_test(NAME mpi.ingest.${case} COMMAND ${ROLD_INGEST_MPI_DRIVER} ${case})
    set_tests_properties(mpi.ingest.${case} PROPERTIES LABELS mpi FIXTURES_REQUIRED rold_ingest_mpi TIMEOUT 900
                         ENVIRONMENT "${ROLD_MPI_ENV}")
  endforeach()
endif()
