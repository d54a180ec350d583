// JSON forms of the daemon's messages, shared by guidelockctl (status --json, events --json) and
// guidelock-console (its page and its /metrics). Non-finite numbers are null.
#pragma once

#include <nlohmann/json.hpp>

#include "idl/guidelock.h"

namespace gl::client {

nlohmann::json json_number(double v);
nlohmann::json status_json(const gl_msg_Status& s);
// Status.tracked: each value with its sigma, source and (T_max, H) configured value and drift.
nlohmann::json tracked_json(const gl_msg_TrackedScale& t);
nlohmann::json event_json(const gl_msg_LockEvent& e);

}  // namespace gl::client
