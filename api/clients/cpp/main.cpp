// sre_client_demo: send one scan to an SRE server, read the layers back, print a summary.
//
//   sre_client_demo [--url http://127.0.0.1:8000] [--token T] [--points scan.xyz.f32]
//                   [--grid SIZE RESOLUTION YAW_BINS] [--check-errors] [--map]
//
// --points reads raw little-endian float32 x, y, z triples (sensor frame, metres); without it a
// synthetic scan is made: a level floor 1.7 m below the sensor and a wall with a 1 m doorway
// 3 m ahead. The sensor sits 1.7 m above the base (sensor_to_base), the base at the origin.
// --check-errors also sends an N x 2 array and expects the server's 422 (field points.shape).
// --map then creates a terrain map, adds the scan twice (the second 0.2 m further on), prints the
// map's summary, checks that an older stamp gets 409 stale_scan, and deletes the map.
// Exit status: 0 success, 1 an API error, 2 bad usage.
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <iterator>
#include <optional>
#include <fstream>
#include <iostream>
#include <string>
#include <vector>

#include "sre_client.hpp"

namespace {

std::vector<float> synthetic_scan() {
  std::vector<float> xyz;
  const float h = 1.7f;  // sensor height above the floor [m]
  for (float x = 0.5f; x < 3.0f; x += 0.04f)
    for (float y = -2.5f; y <= 2.5f; y += 0.04f) xyz.insert(xyz.end(), {x, y, -h});
  for (float y = -2.5f; y <= 2.5f; y += 0.04f) {  // wall at x = 3 m with a doorway |y| < 0.5 m
    if (std::fabs(y) < 0.5f) continue;
    for (float z = -h; z <= 0.5f; z += 0.04f) xyz.insert(xyz.end(), {3.0f, y, z});
  }
  return xyz;
}

std::vector<float> read_points(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw std::runtime_error("cannot open " + path);
  std::vector<char> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (bytes.size() % 12 != 0) throw std::runtime_error(path + ": size is not a multiple of 12 bytes (3 x float32)");
  std::vector<float> xyz(bytes.size() / 4);
  std::memcpy(xyz.data(), bytes.data(), bytes.size());
  return xyz;
}

void summary(const sre::AnalyzeResult& r) {
  std::printf("version: %s\n", r.version.c_str());
  std::printf("points: raw=%lld filtered=%lld\n", static_cast<long long>(r.points_raw),
              static_cast<long long>(r.points_filtered));
  std::printf("recommended_mode: %s\n", r.recommended_mode ? r.recommended_mode->c_str() : "none");
  for (const sre::ModeSummary& m : r.modes)
    std::printf("mode: %s feasible=%s S=%s\n", m.name.c_str(), m.feasible ? "yes" : "no",
                m.score ? std::to_string(*m.score).c_str() : "-");
  std::printf("grid: frame=%s resolution=%g shape=%lldx%lld origin=(%g, %g) yaw_bins=%lld\n", r.grid_frame.c_str(),
              r.resolution, static_cast<long long>(r.rows), static_cast<long long>(r.cols), r.origin[0], r.origin[1],
              static_cast<long long>(r.yaw_bins));
  std::printf("layers: %zu\n", r.layer_order.size());
  for (const std::string& name : r.layer_order) {
    const sre::Array& a = r.layers.at(name);
    std::string shape;
    for (size_t i = 0; i < a.shape.size(); ++i) shape += (i ? "x" : "") + std::to_string(a.shape[i]);
    std::printf("  %-16s %s %s\n", name.c_str(), a.dtype.c_str(), shape.c_str());
  }
  if (r.layers.count("cost")) {  // NaN = unknown, 1.0 = lethal for every mode
    const std::vector<float> cost = r.layers.at("cost").as_float();
    size_t known = 0, lethal = 0;
    double sum = 0.0;
    for (float c : cost) {
      if (std::isnan(c)) continue;
      ++known;
      if (c >= 1.0f) ++lethal;
      else sum += c;
    }
    std::printf("cost: cells=%zu known=%zu lethal=%zu mean_traversable=%.4f\n", cost.size(), known, lethal,
                known > lethal ? sum / static_cast<double>(known - lethal) : 0.0);
  }
  std::printf("timings_ms:");
  for (const auto& [stage, ms] : r.timings_ms) std::printf(" %s=%.1f", stage.c_str(), ms);
  std::printf("\n");
}

// Create a map, fuse the scan from two poses, check the stale-scan error, delete the map.
int map_demo(const sre::Client& client, const std::vector<float>& xyz, const std::optional<sre::GridRequest>& grid) {
  const sre::MapResult made = client.create_map(grid, "odom");
  std::printf("map: created id=%s frame=%s scans=%lld\n", made.id.c_str(), made.frame_id.c_str(),
              static_cast<long long>(made.scans));
  sre::MapScanRequest scan;
  scan.points = xyz;
  scan.sensor_to_base.position = {0.0, 0.0, 1.7};
  scan.layers = {"cost", "observed_count"};
  sre::MapResult now;
  for (int k = 0; k < 2; ++k) {
    scan.pose.position = {0.2 * k, 0.0, 0.0};
    scan.stamp = 10.0 + 0.1 * k;
    now = client.add_scan(made.id, scan);
  }
  size_t twice = 0;
  const std::vector<uint8_t> counts_raw = now.layers.at("observed_count").data;   // <u2, little-endian
  for (size_t i = 0; i + 1 < counts_raw.size(); i += 2)
    if ((counts_raw[i] | (counts_raw[i + 1] << 8)) == 2) ++twice;
  std::printf("map: scans=%lld stamp=%.1f known=%lld seen_twice=%zu grid=%lldx%lld origin=(%g, %g) layers=%zu\n",
              static_cast<long long>(now.scans), now.stamp.value_or(NAN), static_cast<long long>(now.known_cells),
              twice, static_cast<long long>(now.grid.rows), static_cast<long long>(now.grid.cols), now.grid.origin[0],
              now.grid.origin[1], now.layer_order.size());
  scan.stamp = 5.0;
  try {
    client.add_scan(made.id, scan);
    std::printf("stale check: FAILED (an older scan was accepted)\n");
    return 1;
  } catch (const sre::ApiError& e) {
    std::printf("stale check: status=%ld code=%s field=%s\n", e.status, e.code.c_str(), e.field.c_str());
    if (e.status != 409 || e.code != "stale_scan") return 1;
  }
  client.delete_map(made.id);
  try {
    client.add_scan(made.id, scan);
    return 1;
  } catch (const sre::ApiError& e) {
    std::printf("deleted: status=%ld code=%s\n", e.status, e.code.c_str());
    if (e.status != 404) return 1;
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::string url = "http://127.0.0.1:8000", token, points_path;
  bool check_errors = false, map = false;
  std::optional<sre::GridRequest> grid;
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    auto need = [&](int k) {
      if (i + k >= argc) {
        std::fprintf(stderr, "%s needs %d value(s)\n", arg.c_str(), k);
        std::exit(2);
      }
    };
    if (arg == "--url") need(1), url = argv[++i];
    else if (arg == "--token") need(1), token = argv[++i];
    else if (arg == "--points") need(1), points_path = argv[++i];
    else if (arg == "--grid") {
      need(3);
      sre::GridRequest g;
      g.size_x = g.size_y = std::atof(argv[++i]);
      g.resolution = std::atof(argv[++i]);
      g.yaw_bins = std::atoi(argv[++i]);
      grid = g;
    } else if (arg == "--check-errors") check_errors = true;
    else if (arg == "--map") map = true;
    else {
      std::fprintf(stderr, "usage: %s [--url URL] [--token T] [--points FILE] [--grid SIZE RES YAW_BINS] "
                           "[--check-errors] [--map]\n", argv[0]);
      return 2;
    }
  }
  try {
    const sre::Client client(url, token, /*timeout_ms=*/60000, /*connect_timeout_ms=*/5000);
    sre::AnalyzeRequest req;
    req.points = points_path.empty() ? synthetic_scan() : read_points(points_path);
    req.sensor_to_base.position = {0.0, 0.0, 1.7};
    req.grid = grid;
    std::printf("health: %s\n", client.health().c_str());
    std::printf("sre_client: POST %s/v1/analyze with %zu points\n", url.c_str(), req.points.size() / 3);
    summary(client.analyze(req));

    if (check_errors) {
      sre::AnalyzeRequest bad;
      bad.points = {1.0f, 2.0f, 3.0f, 4.0f};
      bad.columns = 2;
      try {
        client.analyze(bad);
        std::printf("error check: FAILED (an N x 2 scan was accepted)\n");
        return 1;
      } catch (const sre::ApiError& e) {
        std::printf("error check: status=%ld code=%s field=%s\n", e.status, e.code.c_str(), e.field.c_str());
        if (e.status != 422 || e.field != "points.shape") return 1;
      }
    }
    if (map && map_demo(client, req.points, grid) != 0) return 1;
  } catch (const sre::ApiError& e) {
    std::fprintf(stderr, "sre_client: API error status=%ld code=%s field=%s: %s\n", e.status, e.code.c_str(),
                 e.field.c_str(), e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "sre_client: %s\n", e.what());
    return 1;
  }
  return 0;
}
