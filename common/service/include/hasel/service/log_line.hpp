// One log line to stderr in one write. The components of a container (`hasel container`)
// share stderr: a line written in pieces (`std::cerr << a << b`, one write() each) can be split
// by another component's line, and a summary line that no longer starts a line is not found
// by the run's verdict.
//
//   service::LogLine() << instance << ": reference back at " << q_mm << " mm";  // adds '\n'
#pragma once

#include <iostream>
#include <sstream>
#include <string>

namespace hasel::service {

class LogLine {
 public:
  LogLine() = default;
  LogLine(const LogLine&) = delete;
  LogLine& operator=(const LogLine&) = delete;
  template <typename T>
  LogLine& operator<<(const T& value) {
    text_ << value;
    return *this;
  }
  ~LogLine() {
    text_ << '\n';
    std::cerr << text_.str() << std::flush;
  }

 private:
  std::ostringstream text_;
};

}  // namespace hasel::service
