// Umbrella header of the hasel C++ layer over the Cyclone DDS C API.
#pragma once

#include "hasel/dds/data_reader.hpp"
#include "hasel/dds/data_writer.hpp"
#include "hasel/dds/domain_participant.hpp"
#include "hasel/dds/entity.hpp"
#include "hasel/dds/error.hpp"
#include "hasel/dds/qos.hpp"
#include "hasel/dds/qos_profiles.hpp"
#include "hasel/dds/strings.hpp"
#include "hasel/dds/topic.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/dds/waitset.hpp"
