# Every tests/core/*_test.cc is its own GoogleTest executable linked to handlift_core.
file(GLOB CORE_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(src ${CORE_TESTS})
  get_filename_component(name ${src} NAME_WE)
  handlift_add_test(core_${name} SOURCES ${src} LIBS handlift_core)
endforeach()
