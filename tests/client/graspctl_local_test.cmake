# Runs graspctl solve --local on the paper's request files and checks the
# JSON answer, the table, and the exit status of bad requests.
function(run_ok file out_var)
  execute_process(COMMAND ${GRASPCTL} solve --local --request ${DATA}/${file} --json
    RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "graspctl failed on ${file}: ${rc} ${err}")
  endif()
  set(${out_var} "${out}" PARENT_SCOPE)
endfunction()

run_ok(paper_gravity_margin0.json out)
string(JSON status GET "${out}" status)
string(JSON iters GET "${out}" initial iterations)
string(JSON init GET "${out}" initial initializer)
if(NOT status STREQUAL "OPTIMAL" OR NOT iters EQUAL 65 OR NOT init STREQUAL "PAPER_ITERATION")
  message(FATAL_ERROR "gravity case: ${status} ${iters} ${init}")
endif()
# Fields with default values are printed too (proto3 JSON, always print).
string(JSON warm GET "${out}" warmStarted)
if(NOT warm STREQUAL "OFF")
  message(FATAL_ERROR "warmStarted missing or true: ${warm}")
endif()

run_ok(paper_wrench_margin20.json out)
string(JSON iters GET "${out}" initial iterations)
if(NOT iters EQUAL 75)
  message(FATAL_ERROR "external wrench case: ${iters} initial iterations")
endif()

execute_process(COMMAND ${GRASPCTL} solve --local --request ${DATA}/paper_gravity_margin20.json
  RESULT_VARIABLE rc OUTPUT_VARIABLE out)
if(NOT rc EQUAL 0 OR NOT out MATCHES "status: OPTIMAL" OR NOT out MATCHES "min margin")
  message(FATAL_ERROR "table output: ${rc} ${out}")
endif()

# A bad request: non-zero exit, one line naming the contact and field.
file(READ ${DATA}/paper_gravity_margin0.json good)
string(REPLACE "\"friction\": 0.5" "\"friction\": -0.5" bad "${good}")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/bad_friction.json "${bad}")
execute_process(COMMAND ${GRASPCTL} solve --local --request ${CMAKE_CURRENT_BINARY_DIR}/bad_friction.json
  RESULT_VARIABLE rc ERROR_VARIABLE err)
if(rc EQUAL 0 OR NOT err MATCHES "INVALID_INPUT: contact 0: friction")
  message(FATAL_ERROR "bad friction: ${rc} ${err}")
endif()

execute_process(COMMAND ${GRASPCTL} solve --local --request /nonexistent.json
  RESULT_VARIABLE rc ERROR_VARIABLE err)
if(rc EQUAL 0 OR NOT err MATCHES "cannot read")
  message(FATAL_ERROR "missing file: ${rc} ${err}")
endif()

# An unreachable server: a clear one-line error and the transport exit code.
execute_process(COMMAND ${GRASPCTL} solve --server 127.0.0.1:1 --timeout 2
  --request ${DATA}/paper_gravity_margin0.json
  RESULT_VARIABLE rc ERROR_VARIABLE err)
if(NOT rc EQUAL 4 OR NOT err MATCHES "cannot reach graspd at 127.0.0.1:1")
  message(FATAL_ERROR "unreachable server: ${rc} ${err}")
endif()

# stream --local: the paper's 65 initial iterations, one line each.
execute_process(COMMAND ${GRASPCTL} stream --local --request ${DATA}/paper_gravity_margin0.json
  RESULT_VARIABLE rc OUTPUT_VARIABLE out)
string(REGEX MATCHALL "initial +[0-9]+ " lines "${out}")
list(LENGTH lines n)
if(NOT rc EQUAL 0 OR NOT n EQUAL 65)
  message(FATAL_ERROR "stream --local: ${rc}, ${n} initial lines")
endif()
