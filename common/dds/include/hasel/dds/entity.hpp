// Move-only ownership of one Cyclone entity handle.
//
// Cyclone deletes an entity's children together with it (deleting a participant deletes its
// topics, writers, readers, conditions and waitsets). A C++ wrapper of a child can therefore
// outlive its entity. To never dds_delete() a handle that is already gone (a stale handle
// could in principle be reused by a new entity), every wrapper owns a "liveness token" and
// keeps weak references to the tokens of all its ancestors: the destructor deletes the entity
// only if no ancestor wrapper has deleted (and thereby already removed) it. Using a child
// whose parent is gone is safe too: Cyclone rejects the dead handle and the call throws Error.
#pragma once

#include <dds/dds.h>

#include <memory>
#include <vector>

namespace hasel::dds {

class Entity {
 public:
  Entity(const Entity&) = delete;
  Entity& operator=(const Entity&) = delete;
  Entity(Entity&& o) noexcept;
  Entity& operator=(Entity&& o) noexcept;
  ~Entity() { reset(); }

  // The Cyclone handle, for calls this layer does not wrap. 0 after a move.
  dds_entity_t handle() const noexcept { return handle_; }
  explicit operator bool() const noexcept { return handle_ > 0; }

  // Deletes the entity now (and with it, Cyclone's children of it). Idempotent.
  void reset() noexcept;

  // Domain id of the entity (dds_get_domainid).
  dds_domainid_t domain_id() const;

 protected:
  using Lineage = std::vector<std::weak_ptr<const void>>;

  Entity() = default;
  // Takes ownership of `handle`; `parent` is the parent wrapper (nullptr for roots).
  Entity(dds_entity_t handle, const Entity* parent);

  // Whether every ancestor wrapper is still alive (so our handle should still be valid).
  bool ancestors_alive() const noexcept;

 private:
  dds_entity_t handle_ = 0;
  std::shared_ptr<const void> token_;
  Lineage ancestors_;
};

}  // namespace hasel::dds
