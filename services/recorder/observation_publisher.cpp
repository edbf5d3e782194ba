#include "observation_publisher.hpp"

#include <ostream>

namespace hasel::recorder {

ObservationPublisher::ObservationPublisher(dds::DomainParticipant& pp, std::ostream& log,
                                           observe::ObservationConfig config)
    : builder_(config), topic_(pp) {
  try {
    writer_ = std::make_unique<dds::DataWriter<msg::Observation>>(
        pp, topic_, dds::topic_qos<msg::Observation>());
  } catch (const dds::Error& e) {
    if (e.code() != DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) throw;
    log << "recorder: the security permissions do not grant " << dds::topic_names::kObservation
        << ": no Observation for the dashboard (`hasel security init --force` makes material "
           "that grants it)"
        << std::endl;
  }
}

void ObservationPublisher::on_sample(std::size_t topic, const void* sample) {
  if (writer_) builder_.on_sample(topic, sample);
}

void ObservationPublisher::publish_due(int64_t now_ns, bool all) {
  if (!writer_) return;
  builder_.take_due(
      now_ns,
      [this](const msg::Observation& o) {
        writer_->write(o);
        ++published_;
      },
      all);
}

}  // namespace hasel::recorder
