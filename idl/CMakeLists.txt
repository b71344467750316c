# Generated code lives in the build tree only.

# --- DDS types (fastddsgen) -------------------------------------------------
find_program(FASTDDSGEN fastddsgen REQUIRED)
set(IDL_OUT ${CMAKE_CURRENT_BINARY_DIR}/dds)
set(LANDMARC_IDL_FILES landmarc.idl landmarc_internal.idl landmarc_alarms.idl)
set(IDL_GENERATED)
foreach(idl ${LANDMARC_IDL_FILES})
  get_filename_component(base ${idl} NAME_WE)
  set(outs ${IDL_OUT}/${base}.cxx ${IDL_OUT}/${base}.h
           ${IDL_OUT}/${base}PubSubTypes.cxx ${IDL_OUT}/${base}PubSubTypes.h)
  add_custom_command(
    OUTPUT ${outs}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${IDL_OUT}
    COMMAND ${FASTDDSGEN} -replace -d ${IDL_OUT} ${CMAKE_CURRENT_SOURCE_DIR}/${idl}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${idl}
    COMMENT "fastddsgen ${idl}"
    VERBATIM)
  list(APPEND IDL_GENERATED ${outs})
endforeach()
add_library(landmarc_dds_types STATIC ${IDL_GENERATED})
target_include_directories(landmarc_dds_types PUBLIC ${IDL_OUT})
target_link_libraries(landmarc_dds_types PUBLIC fastcdr fastrtps)
set_target_properties(landmarc_dds_types PROPERTIES POSITION_INDEPENDENT_CODE ON)

# --- Protobuf schemas (site file, reader reports) ---------------------------
set(PROTO_OUT ${CMAKE_CURRENT_BINARY_DIR}/proto)
file(MAKE_DIRECTORY ${PROTO_OUT})
set(LANDMARC_PROTO_FILES site.proto simulation.proto reader_report.proto)
set(PROTO_GENERATED)
foreach(proto ${LANDMARC_PROTO_FILES})
  get_filename_component(base ${proto} NAME_WE)
  set(outs ${PROTO_OUT}/${base}.pb.cc ${PROTO_OUT}/${base}.pb.h)
  add_custom_command(
    OUTPUT ${outs}
    COMMAND protobuf::protoc --cpp_out=${PROTO_OUT} -I ${CMAKE_CURRENT_SOURCE_DIR}
            ${CMAKE_CURRENT_SOURCE_DIR}/${proto}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${proto}
    COMMENT "protoc ${proto}"
    VERBATIM)
  list(APPEND PROTO_GENERATED ${outs})
endforeach()
add_library(landmarc_proto STATIC ${PROTO_GENERATED})
target_include_directories(landmarc_proto PUBLIC ${PROTO_OUT})
target_link_libraries(landmarc_proto PUBLIC protobuf::libprotobuf)
set_target_properties(landmarc_proto PROPERTIES POSITION_INDEPENDENT_CODE ON)
