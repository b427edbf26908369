// The metadata of an ONNX file, read from its bytes: onnxruntime-web does not expose a model's
// metadata_props, so the page reads them itself. An ONNX file is a protobuf ModelProto; its
// top-level fields are scanned (every field skipped by its wire type) and the repeated field 14,
// metadata_props (StringStringEntryProto: key = 1, value = 2), collected. The graph is not parsed.

const METADATA_PROPS = 14;
const IR_VERSION = 1;
const PRODUCER_NAME = 2;

class Reader {
  constructor(bytes, start = 0, end = bytes.length) {
    this.bytes = bytes;
    this.at = start;
    this.end = end;
  }

  varint() {
    // up to 2^53 exactly (JavaScript numbers): multiplication, not 32-bit shifts
    let value = 0;
    let scale = 1;
    for (let i = 0; i < 10; i += 1) {
      if (this.at >= this.end) throw new Error("truncated varint");
      const byte = this.bytes[this.at++];
      value += (byte & 0x7f) * scale;
      if (byte < 0x80) return value;
      scale *= 128;
    }
    throw new Error("varint longer than 10 bytes");
  }

  skip(wire) {
    if (wire === 0) this.varint();
    else if (wire === 1) this.at += 8;
    else if (wire === 2) this.at += this.varint();
    else if (wire === 5) this.at += 4;
    else throw new Error(`unsupported protobuf wire type ${wire}`);
    if (this.at > this.end) throw new Error("truncated field");
  }

  // [field number, wire type, (for wire type 2) a Reader over the field's bytes]
  *fields() {
    while (this.at < this.end) {
      const tag = this.varint();
      const field = Math.floor(tag / 8);
      const wire = tag % 8;
      if (field === 0) throw new Error("field number 0");
      if (wire === 2) {
        const length = this.varint();
        const start = this.at;
        this.at += length;
        if (this.at > this.end) throw new Error("truncated field");
        yield [field, wire, new Reader(this.bytes, start, start + length)];
      } else {
        const start = this.at;
        this.skip(wire);
        yield [field, wire, new Reader(this.bytes, start, this.at)];
      }
    }
  }

  text() {
    return new TextDecoder("utf-8", { fatal: true }).decode(this.bytes.subarray(this.at, this.end));
  }
}

// {irVersion, producer, metadata: {key: value}} of an ONNX file (Uint8Array). Throws an Error that
// says what is wrong when the bytes are not a ModelProto.
export function onnxMetadata(bytes) {
  if (!(bytes instanceof Uint8Array) || bytes.length === 0) throw new Error("an empty file is not an ONNX model");
  const metadata = {};
  let irVersion = null;
  let producer = "";
  let sawGraph = false;
  try {
    for (const [field, wire, body] of new Reader(bytes).fields()) {
      if (field === IR_VERSION && wire === 0) irVersion = body.varint();
      else if (field === PRODUCER_NAME && wire === 2) producer = body.text();
      else if (field === 7 && wire === 2) sawGraph = true;
      else if (field === METADATA_PROPS && wire === 2) {
        let key = null;
        let value = "";
        for (const [f, w, b] of body.fields()) {
          if (f === 1 && w === 2) key = b.text();
          else if (f === 2 && w === 2) value = b.text();
        }
        if (key !== null) metadata[key] = value;
      }
    }
  } catch (error) {
    throw new Error(`not an ONNX model (${error.message})`);
  }
  if (irVersion === null || !sawGraph) throw new Error("not an ONNX model (no IR version or no graph)");
  return { irVersion, producer, metadata };
}
