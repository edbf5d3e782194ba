#include "hasel/dds/entity.hpp"

#include <utility>

#include "hasel/dds/error.hpp"

namespace hasel::dds {

Entity::Entity(dds_entity_t handle, const Entity* parent)
    : handle_(handle), token_(std::make_shared<char>(0)) {
  if (parent != nullptr) {
    ancestors_ = parent->ancestors_;
    ancestors_.push_back(parent->token_);
  }
}

Entity::Entity(Entity&& o) noexcept
    : handle_(std::exchange(o.handle_, 0)),
      token_(std::move(o.token_)),
      ancestors_(std::move(o.ancestors_)) {}

Entity& Entity::operator=(Entity&& o) noexcept {
  if (this != &o) {
    reset();
    handle_ = std::exchange(o.handle_, 0);
    token_ = std::move(o.token_);
    ancestors_ = std::move(o.ancestors_);
  }
  return *this;
}

bool Entity::ancestors_alive() const noexcept {
  for (const auto& a : ancestors_) {
    if (a.expired()) return false;
  }
  return true;
}

void Entity::reset() noexcept {
  if (handle_ > 0 && ancestors_alive()) {
    // Errors are ignored on purpose: there is nothing useful to do about a failed delete
    // in a destructor, and an already-deleted handle is the expected benign case.
    (void)dds_delete(handle_);
  }
  handle_ = 0;
  token_.reset();  // children now know we are gone
  ancestors_.clear();
}

dds_domainid_t Entity::domain_id() const {
  dds_domainid_t id = 0;
  check(dds_get_domainid(handle_, &id), "dds_get_domainid");
  return id;
}

}  // namespace hasel::dds
