# Compiler flags shared by every rold target, applied through rold_options.
add_library(rold_options INTERFACE)
configure_file(${CMAKE_CURRENT_LIST_DIR}/version.h.in ${PROJECT_BINARY_DIR}/generated/rold/version.h)
target_include_directories(rold_options INTERFACE ${PROJECT_BINARY_DIR}/generated)
target_compile_options(rold_options INTERFACE -Wall -Wextra -Wpedantic -Wno-missing-field-initializers)
if(ROLD_WERROR)
  target_compile_options(rold_options INTERFACE -Werror)
endif()
if(ROLD_SANITIZE)
  target_compile_options(rold_options INTERFACE -fsanitize=${ROLD_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  target_link_options(rold_options INTERFACE -fsanitize=${ROLD_SANITIZE})
endif()

# rold_add_library(NAME folder SOURCES ... DEPS ...): one library per folder, its public
# headers (what other folders may include) under <folder>/include/rold/<folder>/.
function(rold_add_library name)
  cmake_parse_arguments(ARG "" "" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(${name} STATIC ${ARG_SOURCES})
  target_include_directories(${name} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(${name} PUBLIC rold_options ${ARG_PUBLIC_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  # Headers under <folder>/src/ are the library's own: its sources include them, and so do
  # its white-box tests under tests/<folder>/, which link <name>_internal; no other library.
  add_library(${name}_internal INTERFACE)
  target_include_directories(${name}_internal INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/src)
  target_link_libraries(${name}_internal INTERFACE ${name})
endfunction()

# `cmake --build build --target format` rewrites the sources with the pinned .clang-format;
# `format-check` fails when a file would change.
find_program(ROLD_CLANG_FORMAT NAMES clang-format-14 clang-format)
if(ROLD_CLANG_FORMAT)
  set(globs "'*.cc' '*.h'")
  add_custom_target(format
    COMMAND sh -c "git ls-files -z -- ${globs} | xargs -0 ${ROLD_CLANG_FORMAT} -i"
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} VERBATIM)
  add_custom_target(format-check
    COMMAND sh -c "git ls-files -z -- ${globs} | xargs -0 ${ROLD_CLANG_FORMAT} --dry-run -Werror"
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR} VERBATIM)
endif()
