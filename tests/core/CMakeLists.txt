# Every tests/core/*_test.cc is its own GoogleTest executable linked to handlift_core.
file(GLOB CORE_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
foreach(src ${CORE_TESTS})
  get_filename_component(name ${src} NAME_WE)
  handlift_add_test(core_${name} SOURCES ${src} LIBS handlift_core)
endforeach()
# Its projected-gradient reference solver is test code that does real work
# (20.8 s under ASan at -O0 against 4.4 s at -O1).
handlift_heavy_test_code(core_qp_test)
