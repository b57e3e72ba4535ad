// Implementation of sre_client.hpp: msgpack-c (C API) for the body, libcurl for HTTP.
#include "sre_client.hpp"

#include <curl/curl.h>
#include <msgpack.h>

#include <cmath>
#include <memory>
#include <mutex>
#include <utility>

namespace sre {
namespace {

bool host_is_little_endian() {
  const uint16_t one = 1;
  uint8_t first;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

// ------------------------------------------------------------------ packing helpers
struct Packer {
  msgpack_sbuffer buf;
  msgpack_packer pk;
  Packer() {
    msgpack_sbuffer_init(&buf);
    msgpack_packer_init(&pk, &buf, msgpack_sbuffer_write);
  }
  ~Packer() { msgpack_sbuffer_destroy(&buf); }
  Packer(const Packer&) = delete;
  Packer& operator=(const Packer&) = delete;

  void str(const std::string& s) {
    msgpack_pack_str(&pk, s.size());
    msgpack_pack_str_body(&pk, s.data(), s.size());
  }
  void doubles(const double* v, size_t n) {
    msgpack_pack_array(&pk, n);
    for (size_t i = 0; i < n; ++i) msgpack_pack_double(&pk, v[i]);
  }
  void pose(const Pose& p) {
    msgpack_pack_map(&pk, 2);
    str("position");
    doubles(p.position.data(), 3);
    str("orientation");
    doubles(p.orientation.data(), 4);
  }
};

// ------------------------------------------------------------------ unpacking helpers
std::string as_string(const msgpack_object& o) {
  if (o.type == MSGPACK_OBJECT_STR) return std::string(o.via.str.ptr, o.via.str.size);
  return "";
}

const msgpack_object* get(const msgpack_object& map, const char* key) {
  if (map.type != MSGPACK_OBJECT_MAP) return nullptr;
  const size_t len = std::strlen(key);
  for (uint32_t i = 0; i < map.via.map.size; ++i) {
    const msgpack_object& k = map.via.map.ptr[i].key;
    if (k.type == MSGPACK_OBJECT_STR && k.via.str.size == len && std::memcmp(k.via.str.ptr, key, len) == 0)
      return &map.via.map.ptr[i].val;
  }
  return nullptr;
}

double as_double(const msgpack_object* o, double fallback = NAN) {
  if (!o) return fallback;
  switch (o->type) {
    case MSGPACK_OBJECT_FLOAT32:
    case MSGPACK_OBJECT_FLOAT64: return o->via.f64;
    case MSGPACK_OBJECT_POSITIVE_INTEGER: return static_cast<double>(o->via.u64);
    case MSGPACK_OBJECT_NEGATIVE_INTEGER: return static_cast<double>(o->via.i64);
    default: return fallback;
  }
}

int64_t as_int(const msgpack_object* o, int64_t fallback = 0) {
  if (!o) return fallback;
  if (o->type == MSGPACK_OBJECT_POSITIVE_INTEGER) return static_cast<int64_t>(o->via.u64);
  if (o->type == MSGPACK_OBJECT_NEGATIVE_INTEGER) return o->via.i64;
  return fallback;
}

size_t itemsize(const std::string& dtype) {
  if (dtype.size() < 3) throw ApiError(0, "unexpected_response", "bad dtype '" + dtype + "'");
  return static_cast<size_t>(std::stoul(dtype.substr(2)));
}

Array decode_array(const msgpack_object& o, const std::string& name) {
  Array a;
  const msgpack_object* dtype = get(o, "dtype");
  const msgpack_object* shape = get(o, "shape");
  const msgpack_object* data = get(o, "data");
  if (!dtype || !shape || !data || shape->type != MSGPACK_OBJECT_ARRAY || data->type != MSGPACK_OBJECT_BIN)
    throw ApiError(0, "unexpected_response", "layer '" + name + "' is not a {dtype, shape, data} map");
  a.dtype = as_string(*dtype);
  for (uint32_t i = 0; i < shape->via.array.size; ++i) a.shape.push_back(as_int(&shape->via.array.ptr[i]));
  a.data.assign(data->via.bin.ptr, data->via.bin.ptr + data->via.bin.size);
  if (a.data.size() != a.size() * itemsize(a.dtype))
    throw ApiError(0, "unexpected_response", "layer '" + name + "': data length does not match its shape");
  return a;
}

// Owns one decoded msgpack document.
struct Unpacked {
  msgpack_unpacked u;
  Unpacked(const std::string& bytes) {
    msgpack_unpacked_init(&u);
    size_t offset = 0;
    if (msgpack_unpack_next(&u, bytes.data(), bytes.size(), &offset) != MSGPACK_UNPACK_SUCCESS)
      throw ApiError(0, "unexpected_response", "the answer is not valid msgpack");
  }
  ~Unpacked() { msgpack_unpacked_destroy(&u); }
  Unpacked(const Unpacked&) = delete;
  Unpacked& operator=(const Unpacked&) = delete;
  const msgpack_object& root() const { return u.data; }
};

// ------------------------------------------------------------------ HTTP
struct HttpAnswer {
  long status = 0;
  std::string content_type;
  std::string body;
};

size_t on_write(char* ptr, size_t size, size_t nmemb, void* userdata) {
  static_cast<std::string*>(userdata)->append(ptr, size * nmemb);
  return size * nmemb;
}

void global_init() {
  static std::once_flag once;
  std::call_once(once, [] { curl_global_init(CURL_GLOBAL_DEFAULT); });
}

HttpAnswer http(const std::string& url, const std::string* body, const std::string& token, long timeout_ms,
                long connect_timeout_ms, const char* accept = "application/msgpack", const char* method = nullptr) {
  global_init();
  std::unique_ptr<CURL, decltype(&curl_easy_cleanup)> curl(curl_easy_init(), curl_easy_cleanup);
  if (!curl) throw ApiError(0, "transport", "curl_easy_init failed");
  curl_slist* headers = nullptr;
  const std::string accept_header = std::string("Accept: ") + accept;
  headers = curl_slist_append(headers, accept_header.c_str());
  headers = curl_slist_append(headers, "Expect:");  // no 100-continue round trip
  if (body) headers = curl_slist_append(headers, "Content-Type: application/msgpack");
  const std::string auth = "Authorization: Bearer " + token;
  if (!token.empty()) headers = curl_slist_append(headers, auth.c_str());
  std::unique_ptr<curl_slist, decltype(&curl_slist_free_all)> header_guard(headers, curl_slist_free_all);

  HttpAnswer answer;
  curl_easy_setopt(curl.get(), CURLOPT_URL, url.c_str());
  curl_easy_setopt(curl.get(), CURLOPT_HTTPHEADER, headers);
  curl_easy_setopt(curl.get(), CURLOPT_TIMEOUT_MS, timeout_ms);
  curl_easy_setopt(curl.get(), CURLOPT_CONNECTTIMEOUT_MS, connect_timeout_ms);
  curl_easy_setopt(curl.get(), CURLOPT_NOSIGNAL, 1L);
  curl_easy_setopt(curl.get(), CURLOPT_WRITEFUNCTION, on_write);
  curl_easy_setopt(curl.get(), CURLOPT_WRITEDATA, &answer.body);
  if (body) {
    curl_easy_setopt(curl.get(), CURLOPT_POST, 1L);
    curl_easy_setopt(curl.get(), CURLOPT_POSTFIELDS, body->data());
    curl_easy_setopt(curl.get(), CURLOPT_POSTFIELDSIZE_LARGE, static_cast<curl_off_t>(body->size()));
  }
  if (method) curl_easy_setopt(curl.get(), CURLOPT_CUSTOMREQUEST, method);
  const CURLcode rc = curl_easy_perform(curl.get());
  if (rc != CURLE_OK) {
    const bool timeout = rc == CURLE_OPERATION_TIMEDOUT;
    throw ApiError(0, timeout ? "client_timeout" : "transport", std::string("request failed: ") + curl_easy_strerror(rc));
  }
  curl_easy_getinfo(curl.get(), CURLINFO_RESPONSE_CODE, &answer.status);
  char* ct = nullptr;
  curl_easy_getinfo(curl.get(), CURLINFO_CONTENT_TYPE, &ct);
  if (ct) answer.content_type = ct;
  return answer;
}

bool is_msgpack(const std::string& content_type) {
  return content_type.rfind("application/msgpack", 0) == 0 || content_type.rfind("application/x-msgpack", 0) == 0 ||
         content_type.rfind("application/vnd.msgpack", 0) == 0;
}

[[noreturn]] void throw_error_answer(const HttpAnswer& a) {
  if (is_msgpack(a.content_type)) {
    Unpacked doc(a.body);
    const msgpack_object* err = get(doc.root(), "error");
    if (err) {
      const msgpack_object* code = get(*err, "code");
      const msgpack_object* message = get(*err, "message");
      const msgpack_object* field = get(*err, "field");
      throw ApiError(a.status, code ? as_string(*code) : "error", message ? as_string(*message) : "",
                     field ? as_string(*field) : "");
    }
  }
  // JSON error bodies (GET endpoints) or a proxy's page: keep the text.
  throw ApiError(a.status, "http_" + std::to_string(a.status), a.body.substr(0, 500));
}

// {dtype: "<f4", shape: [n, cols], data} of row-major floats, little-endian whatever the host.
void pack_points(Packer& p, const std::vector<float>& points, int cols) {
  if (cols <= 0 || points.size() % static_cast<size_t>(cols) != 0)
    throw std::invalid_argument("points.size() must be a multiple of columns");
  const size_t n = points.size() / static_cast<size_t>(cols);
  msgpack_pack_map(&p.pk, 3);
  p.str("dtype");
  p.str("<f4");
  p.str("shape");
  msgpack_pack_array(&p.pk, 2);
  msgpack_pack_uint64(&p.pk, n);
  msgpack_pack_int(&p.pk, cols);
  p.str("data");
  const size_t nbytes = points.size() * sizeof(float);
  msgpack_pack_bin(&p.pk, nbytes);
  if (host_is_little_endian()) {
    msgpack_pack_bin_body(&p.pk, points.data(), nbytes);
  } else {
    std::vector<uint8_t> le(nbytes);
    for (size_t i = 0; i < points.size(); ++i) {
      uint8_t b[4];
      std::memcpy(b, &points[i], 4);
      le[4 * i] = b[3], le[4 * i + 1] = b[2], le[4 * i + 2] = b[1], le[4 * i + 3] = b[0];
    }
    msgpack_pack_bin_body(&p.pk, le.data(), nbytes);
  }
}

void pack_names(Packer& p, const std::vector<std::string>& names) {
  msgpack_pack_array(&p.pk, names.size());
  for (const std::string& name : names) p.str(name);
}

void pack_grid(Packer& p, const GridRequest& g) {
  msgpack_pack_map(&p.pk, 3);
  p.str("size");
  const double size[2] = {g.size_x, g.size_y};
  p.doubles(size, 2);
  p.str("resolution");
  msgpack_pack_double(&p.pk, g.resolution);
  p.str("yaw_bins");
  msgpack_pack_int(&p.pk, g.yaw_bins);
}

GridMeta read_grid(const msgpack_object& root) {
  GridMeta m;
  const msgpack_object* g = get(root, "grid");
  if (!g || g->type != MSGPACK_OBJECT_MAP) return m;
  if (const msgpack_object* f = get(*g, "frame")) m.frame = as_string(*f);
  m.resolution = as_double(get(*g, "resolution"));
  m.yaw_bins = as_int(get(*g, "yaw_bins"));
  if (const msgpack_object* o = get(*g, "origin"); o && o->type == MSGPACK_OBJECT_ARRAY && o->via.array.size == 2)
    m.origin = {as_double(&o->via.array.ptr[0]), as_double(&o->via.array.ptr[1])};
  if (const msgpack_object* sh = get(*g, "shape"); sh && sh->type == MSGPACK_OBJECT_ARRAY && sh->via.array.size == 2)
    m.rows = as_int(&sh->via.array.ptr[0]), m.cols = as_int(&sh->via.array.ptr[1]);
  return m;
}

void read_layers(const msgpack_object& root, std::vector<std::string>& order, std::map<std::string, Array>& layers) {
  const msgpack_object* l = get(root, "layers");
  if (!l || l->type != MSGPACK_OBJECT_MAP) return;
  for (uint32_t i = 0; i < l->via.map.size; ++i) {
    const std::string name = as_string(l->via.map.ptr[i].key);
    order.push_back(name);
    layers.emplace(name, decode_array(l->via.map.ptr[i].val, name));
  }
}

void read_timings(const msgpack_object& root, std::vector<std::pair<std::string, double>>& out) {
  const msgpack_object* t = get(root, "timings_ms");
  if (!t || t->type != MSGPACK_OBJECT_MAP) return;
  for (uint32_t i = 0; i < t->via.map.size; ++i)
    out.emplace_back(as_string(t->via.map.ptr[i].key), as_double(&t->via.map.ptr[i].val));
}

// The msgpack answer of a successful request, or the ApiError of an error answer.
HttpAnswer expect_msgpack(HttpAnswer a, long ok_status) {
  if (a.status != ok_status) throw_error_answer(a);
  if (!is_msgpack(a.content_type))
    throw ApiError(a.status, "unexpected_response", "answer Content-Type is '" + a.content_type + "'");
  return a;
}

MapResult read_map(const std::string& body) {
  Unpacked doc(body);
  const msgpack_object& root = doc.root();
  MapResult r;
  if (const msgpack_object* v = get(root, "version")) r.version = as_string(*v);
  if (const msgpack_object* v = get(root, "id")) r.id = as_string(*v);
  if (const msgpack_object* v = get(root, "frame_id")) r.frame_id = as_string(*v);
  if (const msgpack_object* v = get(root, "stamp"); v && v->type != MSGPACK_OBJECT_NIL) r.stamp = as_double(v);
  r.scans = as_int(get(root, "scans"));
  r.known_cells = as_int(get(root, "known_cells"));
  if (const msgpack_object* v = get(root, "recommended_mode"); v && v->type == MSGPACK_OBJECT_STR)
    r.recommended_mode = as_string(*v);
  r.grid = read_grid(root);
  read_layers(root, r.layer_order, r.layers);
  read_timings(root, r.timings_ms);
  return r;
}

}  // namespace

// ------------------------------------------------------------------ Array
size_t Array::size() const {
  size_t n = 1;
  for (int64_t d : shape) n *= static_cast<size_t>(d);
  return n;
}

std::vector<float> Array::as_float() const {
  std::vector<float> out(size());
  const bool swap = !host_is_little_endian();
  if (dtype == "<f4") {
    for (size_t i = 0; i < out.size(); ++i) {
      uint8_t b[4];
      std::memcpy(b, &data[4 * i], 4);
      if (swap) std::swap(b[0], b[3]), std::swap(b[1], b[2]);
      std::memcpy(&out[i], b, 4);
    }
  } else if (dtype == "<f8") {
    for (size_t i = 0; i < out.size(); ++i) {
      uint8_t b[8];
      std::memcpy(b, &data[8 * i], 8);
      if (swap)
        for (int k = 0; k < 4; ++k) std::swap(b[k], b[7 - k]);
      double d;
      std::memcpy(&d, b, 8);
      out[i] = static_cast<float>(d);
    }
  } else {
    throw std::invalid_argument("as_float: layer dtype is " + dtype);
  }
  return out;
}

std::vector<uint8_t> Array::as_u8() const {
  if (dtype != "|u1") throw std::invalid_argument("as_u8: layer dtype is " + dtype);
  return data;
}

// ------------------------------------------------------------------ Client
Client::Client(std::string base_url, std::string token, long timeout_ms, long connect_timeout_ms)
    : base_url_(std::move(base_url)), token_(std::move(token)), timeout_ms_(timeout_ms),
      connect_timeout_ms_(connect_timeout_ms) {
  while (!base_url_.empty() && base_url_.back() == '/') base_url_.pop_back();
}

std::string Client::health() const {
  HttpAnswer a = http(base_url_ + "/v1/health", nullptr, token_, timeout_ms_, connect_timeout_ms_, "application/json");
  if (a.status != 200) throw_error_answer(a);
  return a.body;
}

AnalyzeResult Client::analyze(const AnalyzeRequest& req) const {
  Packer p;
  size_t entries = 3 + (req.direction ? 1 : 0) + (req.grid ? 1 : 0) + (req.layers.empty() ? 0 : 1) +
                   (req.frame_id.empty() ? 0 : 1);
  msgpack_pack_map(&p.pk, entries);
  p.str("points");
  pack_points(p, req.points, req.columns);
  p.str("pose");
  p.pose(req.pose);
  p.str("sensor_to_base");
  p.pose(req.sensor_to_base);
  if (req.direction) {
    p.str("direction");
    msgpack_pack_double(&p.pk, *req.direction);
  }
  if (req.grid) {
    p.str("grid");
    pack_grid(p, *req.grid);
  }
  if (!req.layers.empty()) {
    p.str("layers");
    pack_names(p, req.layers);
  }
  if (!req.frame_id.empty()) {
    p.str("frame_id");
    p.str(req.frame_id);
  }
  const std::string body(p.buf.data, p.buf.size);

  HttpAnswer a = expect_msgpack(http(base_url_ + "/v1/analyze", &body, token_, timeout_ms_, connect_timeout_ms_), 200);

  Unpacked doc(a.body);
  const msgpack_object& root = doc.root();
  AnalyzeResult r;
  if (const msgpack_object* v = get(root, "version")) r.version = as_string(*v);
  if (const msgpack_object* v = get(root, "frame_id")) r.frame_id = as_string(*v);
  if (const msgpack_object* v = get(root, "recommended_mode"); v && v->type == MSGPACK_OBJECT_STR)
    r.recommended_mode = as_string(*v);
  if (const msgpack_object* modes = get(root, "modes"); modes && modes->type == MSGPACK_OBJECT_ARRAY) {
    for (uint32_t i = 0; i < modes->via.array.size; ++i) {
      const msgpack_object& m = modes->via.array.ptr[i];
      ModeSummary s;
      if (const msgpack_object* name = get(m, "name")) s.name = as_string(*name);
      if (const msgpack_object* f = get(m, "feasible")) s.feasible = f->type == MSGPACK_OBJECT_BOOLEAN && f->via.boolean;
      if (const msgpack_object* score = get(m, "score"); score && score->type == MSGPACK_OBJECT_MAP)
        s.score = as_double(get(*score, "S"));
      r.modes.push_back(s);
    }
  }
  const GridMeta g = read_grid(root);
  r.grid_frame = g.frame, r.resolution = g.resolution, r.origin = g.origin;
  r.rows = g.rows, r.cols = g.cols, r.yaw_bins = g.yaw_bins;
  if (const msgpack_object* stats = get(root, "stats")) {
    if (const msgpack_object* pts = get(*stats, "points")) {
      r.points_raw = as_int(get(*pts, "raw"));
      r.points_filtered = as_int(get(*pts, "filtered"));
    }
  }
  read_layers(root, r.layer_order, r.layers);
  read_timings(root, r.timings_ms);
  return r;
}

MapResult Client::create_map(const std::optional<GridRequest>& grid, const std::string& frame_id) const {
  Packer p;
  msgpack_pack_map(&p.pk, (grid ? 1 : 0) + (frame_id.empty() ? 0 : 1));
  if (grid) {
    p.str("grid");
    pack_grid(p, *grid);
  }
  if (!frame_id.empty()) {
    p.str("frame_id");
    p.str(frame_id);
  }
  const std::string body(p.buf.data, p.buf.size);
  return read_map(expect_msgpack(http(base_url_ + "/v1/maps", &body, token_, timeout_ms_, connect_timeout_ms_), 201)
                      .body);
}

MapResult Client::add_scan(const std::string& map_id, const MapScanRequest& req) const {
  Packer p;
  msgpack_pack_map(&p.pk, 4 + (req.direction ? 1 : 0) + (req.layers.empty() ? 0 : 1));
  p.str("points");
  pack_points(p, req.points, 3);
  p.str("pose");
  p.pose(req.pose);
  p.str("sensor_to_base");
  p.pose(req.sensor_to_base);
  p.str("stamp");
  msgpack_pack_double(&p.pk, req.stamp);
  if (req.direction) {
    p.str("direction");
    msgpack_pack_double(&p.pk, *req.direction);
  }
  if (!req.layers.empty()) {
    p.str("layers");
    pack_names(p, req.layers);
  }
  const std::string body(p.buf.data, p.buf.size);
  const std::string url = base_url_ + "/v1/maps/" + map_id + "/scans";
  return read_map(expect_msgpack(http(url, &body, token_, timeout_ms_, connect_timeout_ms_), 200).body);
}

void Client::delete_map(const std::string& map_id) const {
  HttpAnswer a = http(base_url_ + "/v1/maps/" + map_id, nullptr, token_, timeout_ms_, connect_timeout_ms_,
                      "application/msgpack", "DELETE");
  if (a.status != 204) throw_error_answer(a);
}

}  // namespace sre
