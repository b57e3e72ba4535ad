// C++ client of the SRE traversability service, wire contract /v1 (see api/README.md).
//
// Requests and answers are msgpack; arrays are {dtype, shape, data} with raw little-endian
// C-order bytes. Frames follow REP-103 (x forward, y left, z up, metres); quaternions are
// (x, y, z, w); angles in radians.
//
//   sre::Client client("http://127.0.0.1:8000");
//   sre::AnalyzeRequest req;
//   req.points = xyz;                       // N*3 floats, sensor frame [m]
//   req.sensor_to_base.position = {0, 0, 1.7};
//   sre::AnalyzeResult res = client.analyze(req);   // throws sre::ApiError
//   const sre::Array& cost = res.layers.at("cost"); // <f4 [rows, cols], NaN = unknown
//
// Terrain maps (scans fused into one rolling map, /v1/maps):
//   sre::MapResult map = client.create_map();       // default grid: 20 m x 20 m at 0.1 m
//   sre::MapScanRequest scan;  scan.points = xyz;  scan.stamp = 12.5;  scan.layers = {"cost"};
//   sre::MapResult now = client.add_scan(map.id, scan);   // returned = the scan is in the map
#pragma once

#include <array>
#include <cstdint>
#include <cstring>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace sre {

// An error answer ({error: {code, message, field}}) or a transport failure (status 0, code "transport").
class ApiError : public std::runtime_error {
 public:
  ApiError(long status, std::string code, const std::string& message, std::string field = "")
      : std::runtime_error(message), status(status), code(std::move(code)), field(std::move(field)) {}
  long status;        // HTTP status: 400, 401, 404, 405, 409, 413, 415, 422, 429, 500, 503, 504; 0 = no answer
  std::string code;   // undecodable, unauthorized, body_too_large, too_many_points, invalid, queue_full,
                      // memory_full, not_ready, worker_lost, timeout, map_not_found, stale_scan, ... (api/errors.py ERROR_CODES)
  std::string field;  // the offending request key (e.g. "points.shape"), may be empty
  // 429 and 503 (queue_full, memory_full, not_ready, worker_lost): the server refused or lost the
  // request for its own state; send it again after Retry-After (1 s).
  bool retryable() const { return status == 429 || status == 503; }
};

// An n-d array as on the wire: numpy dtype string ("<f4", "|u1", ...), C-order shape, raw bytes.
struct Array {
  std::string dtype;
  std::vector<int64_t> shape;
  std::vector<uint8_t> data;

  size_t size() const;                  // number of elements
  std::vector<float> as_float() const;  // "<f4" / "<f8" layers as float (NaN = unknown)
  std::vector<uint8_t> as_u8() const;   // "|u1" layers (known, mode, feasible/<m>)
};

// A rigid transform: position [m] and quaternion (x, y, z, w).
struct Pose {
  std::array<double, 3> position{0.0, 0.0, 0.0};
  std::array<double, 4> orientation{0.0, 0.0, 0.0, 1.0};
};

struct GridRequest {
  double size_x = 10.0, size_y = 10.0;  // [m]
  double resolution = 0.1;              // [m / cell]
  int yaw_bins = 16;
};

struct AnalyzeRequest {
  std::vector<float> points;            // N * 3 floats x, y, z [m], sensor frame, row-major
  Pose pose;                            // T_world_base (with the IMU's roll and pitch)
  Pose sensor_to_base;                  // T_base_sensor
  std::optional<double> direction;      // world yaw of motion [rad]; default the base's yaw
  std::optional<GridRequest> grid;      // default: the server's (10 m x 10 m at 0.1 m, 16 yaw bins)
  std::vector<std::string> layers;      // names to return; empty = all
  std::string frame_id;                 // name of the pose's frame; empty = "world"
  // Only for tests of the error path: send points with this many columns (default 3).
  int columns = 3;
};

struct ModeSummary {
  std::string name;
  bool feasible = false;
  std::optional<double> score;          // S = F - A - G of the best placement
};

struct AnalyzeResult {
  std::string version;
  std::string frame_id;
  std::optional<std::string> recommended_mode;
  std::vector<ModeSummary> modes;
  // grid metadata: origin = outer corner of cell (0, 0) [m]; shape = rows (y), cols (x)
  std::string grid_frame;
  double resolution = 0.0;
  std::array<double, 2> origin{0.0, 0.0};
  int64_t rows = 0, cols = 0, yaw_bins = 0;
  int64_t points_raw = 0, points_filtered = 0;
  std::vector<std::string> layer_order;  // layer names in the answer's order
  std::map<std::string, Array> layers;
  std::vector<std::pair<std::string, double>> timings_ms;
};

// Grid metadata of an answer: origin = outer corner of cell (0, 0) [m]; shape = rows (y), cols (x).
struct GridMeta {
  std::string frame;
  double resolution = 0.0;
  std::array<double, 2> origin{0.0, 0.0};
  int64_t rows = 0, cols = 0, yaw_bins = 0;
};

struct MapScanRequest {
  std::vector<float> points;            // N * 3 floats x, y, z [m], sensor frame, row-major
  Pose pose;                            // T_world_base in the map's world frame
  Pose sensor_to_base;                  // T_base_sensor
  std::optional<double> direction;      // world yaw of motion [rad]; default the base's yaw
  double stamp = 0.0;                   // acquisition time [s]; scans must come in stamp order
  std::vector<std::string> layers;      // map layers to return; empty = none
};

struct MapResult {
  std::string version, id, frame_id;
  std::optional<double> stamp;          // newest scan applied [s]; empty before the first
  int64_t scans = 0, known_cells = 0;
  GridMeta grid;
  std::optional<std::string> recommended_mode;  // after add_scan: the scan's own recommendation
  std::vector<std::string> layer_order;
  std::map<std::string, Array> layers;
  std::vector<std::pair<std::string, double>> timings_ms;
};

class Client {
 public:
  // base_url like "http://127.0.0.1:8000"; token = bearer token when the server has auth on.
  explicit Client(std::string base_url, std::string token = "", long timeout_ms = 60000,
                  long connect_timeout_ms = 5000);
  AnalyzeResult analyze(const AnalyzeRequest& request) const;  // POST /v1/analyze; throws ApiError
  std::string health() const;                                  // GET /v1/health (JSON text); throws ApiError
  // POST /v1/maps: a new, empty map (grid default 20 m x 20 m at 0.1 m; frame_id default "world").
  MapResult create_map(const std::optional<GridRequest>& grid = std::nullopt, const std::string& frame_id = "") const;
  // POST /v1/maps/{id}/scans: fuse one scan; throws ApiError (409 stale_scan, 404 map_not_found, ...).
  MapResult add_scan(const std::string& map_id, const MapScanRequest& scan) const;
  void delete_map(const std::string& map_id) const;            // DELETE /v1/maps/{id}

 private:
  std::string base_url_, token_;
  long timeout_ms_, connect_timeout_ms_;
};

}  // namespace sre
