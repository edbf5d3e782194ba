# Topic types of the rig, compiled by Cyclone's idlc into C (hasel.h / hasel.c).
#
# Cyclone 0.10's idlc_generate() makes an INTERFACE library whose INTERFACE_SOURCES carry the
# generated hasel.c, so EVERY target linking it would compile its own copy of the
# hasel_*_desc descriptors: two libraries linking it into one executable then clash
# (duplicate symbols). So the generated target is private (hasel_idl_generated) and the
# target others link, hasel_idl, is a static library that compiles hasel.c exactly once.
idlc_generate(TARGET hasel_idl_generated FILES hasel.idl)

get_target_property(_hasel_idl_sources hasel_idl_generated INTERFACE_SOURCES)
add_library(hasel_idl STATIC ${_hasel_idl_sources})
set_source_files_properties(${_hasel_idl_sources} PROPERTIES GENERATED TRUE)
add_dependencies(hasel_idl hasel_idl_generated_generate)
target_include_directories(hasel_idl PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(hasel_idl PUBLIC CycloneDDS::ddsc)
set_target_properties(hasel_idl PROPERTIES POSITION_INDEPENDENT_CODE ON LINKER_LANGUAGE C)
