#include "hasel/service/run_main.hpp"

#include <iostream>

#include "hasel/control/config_files.hpp"
#include "hasel/dds/security.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/service/log_line.hpp"

namespace hasel::service {

using nlohmann::json;

// One write per line: the components of a container share stderr.
void print_summary(const std::string& instance, const json& j) {
  std::cerr << (instance + " summary " + j.dump() + "\n") << std::flush;
}

void print_summary(const Common& c, json j) {
  if (const dds::SecurityReport sec = dds::security_report(); sec.active) {
    // What DDS Security refused during the run (dds::SecurityMonitor).
    j["security"] = {{"refused_participants", sec.refused_participants()},
                     {"unauthenticated", sec.unauthenticated},
                     {"not_authenticated", sec.not_authenticated},
                     {"handshake_failures", sec.handshake_failures},
                     {"refused_endpoints", sec.refused_endpoints},
                     {"refused", sec.refused}};
  }
  deploy::Verdict v;
  v.add_summary(c.instance, j, c.health);
  if (v.checks().empty()) {
    // Nothing of this summary has a threshold (a lockstep reference generator, say): no
    // verdict of its own (one that checked nothing would not pass); the run's verdict judges it.
    print_summary(c.instance, j);
    service::LogLine() << c.instance << ": health: no figure of this summary has a threshold";
    return;
  }
  j["health"] = v.to_json();
  print_summary(c.instance, j);
  for (const auto& line : v.lines(c.instance)) std::cerr << (line + "\n");
  std::cerr << std::flush;
}

int run_main(const std::string& service, const std::function<int()>& body) {
  try {
    return body();
  } catch (const ConfigError& e) {
    service::LogLine() << service << ": configuration error: " << e.what();
    return 2;
  } catch (const control::ConfigFileError& e) {
    service::LogLine() << service << ": configuration error: " << e.what();
    return 2;
  } catch (const model::ModelFileError& e) {
    service::LogLine() << service << ": configuration error: " << e.what();
    return 2;
  } catch (const PeerTimeout& e) {
    service::LogLine() << service << ": peer timeout: " << e.what();
    return 3;
  } catch (const std::exception& e) {
    service::LogLine() << service << ": error: " << e.what();
    return 1;
  }
}

int serve(int argc, char** argv, const std::string& service, const std::string& description,
          const std::function<int(const Options&, Signals&)>& body) {
  Signals& sig = Signals::install();
  const auto opt = parse_args(argc, argv, service, description);
  if (!opt) return 0;
  return run_main(service, [&] { return body(*opt, sig); });
}

}  // namespace hasel::service
