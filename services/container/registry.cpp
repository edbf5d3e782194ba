// The one place where a service's own headers are included outside its folder: each service's
// run function (services/<name>/<name>_dds.hpp) is the public interface of its service library,
// which its executable and the container both call. No service includes another's headers.
#include "hasel/container/registry.hpp"

#include "amplifier_output_dds.hpp"
#include "controller_dds.hpp"
#include "plant_simulator_dds.hpp"
#include "reference_generator_dds.hpp"
#include "sensor_acquisition_dds.hpp"

namespace hasel::container {

const std::vector<ServiceEntry>& service_registry() {
  static const std::vector<ServiceEntry> kServices = {
      {"reference_generator", services::kReferenceGeneratorDescription,
       services::run_reference_generator},
      {"sensor_acquisition", services::kSensorAcquisitionDescription,
       services::run_sensor_acquisition},
      {"controller", services::kControllerDescription, services::run_controller},
      {"amplifier_output", services::kAmplifierOutputDescription, services::run_amplifier_output},
      {"plant_simulator", services::kPlantSimulatorDescription, services::run_plant_simulator},
  };
  return kServices;
}

const ServiceEntry* find_service(const std::string& name) {
  for (const auto& e : service_registry()) {
    if (e.name == name) return &e;
  }
  return nullptr;
}

std::string service_names() {
  std::string s;
  for (const auto& e : service_registry()) s += (s.empty() ? "" : ", ") + e.name;
  return s;
}

}  // namespace hasel::container
