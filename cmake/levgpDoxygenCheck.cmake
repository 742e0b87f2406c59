# Runs Doxygen on the project's Doxyfile with the output redirected to OUTPUT_DIR and fails on any
# warning (cmake -DDOXYGEN=... -DSOURCE_DIR=... -DOUTPUT_DIR=... -P levgpDoxygenCheck.cmake).
file(MAKE_DIRECTORY ${OUTPUT_DIR})
file(READ ${SOURCE_DIR}/Doxyfile config)
string(APPEND config "\nOUTPUT_DIRECTORY = ${OUTPUT_DIR}\nWARN_LOGFILE = ${OUTPUT_DIR}/warnings.log\n")
file(WRITE ${OUTPUT_DIR}/Doxyfile "${config}")
execute_process(COMMAND ${DOXYGEN} ${OUTPUT_DIR}/Doxyfile WORKING_DIRECTORY ${SOURCE_DIR}
  RESULT_VARIABLE result OUTPUT_QUIET ERROR_VARIABLE errors)
file(READ ${OUTPUT_DIR}/warnings.log warnings)
if(NOT result EQUAL 0 OR NOT warnings STREQUAL "")
  message(FATAL_ERROR "doxygen failed (exit ${result}):\n${warnings}${errors}")
endif()
message(STATUS "doxygen: no warnings; HTML in ${OUTPUT_DIR}/html")
