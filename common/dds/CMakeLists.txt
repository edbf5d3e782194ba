# hasel_dds: typed RAII C++ layer over the Cyclone DDS C API (see README.md).
add_library(hasel_dds STATIC
  src/domain_participant.cpp
  src/entity.cpp
  src/error.cpp
  src/qos.cpp
  src/security_monitor.cpp
)
add_library(hasel::dds ALIAS hasel_dds)
target_include_directories(hasel_dds PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# hasel_idl is PUBLIC: topics.hpp includes the generated hasel.h.
target_link_libraries(hasel_dds PUBLIC hasel_idl CycloneDDS::ddsc Threads::Threads ${CMAKE_DL_LIBS})
set_target_properties(hasel_dds PROPERTIES POSITION_INDEPENDENT_CODE ON)
