// A narrow C face of oneDNN's matmul primitive for `src/onednn/mod.rs`.
//
// Why a shim instead of Rust declarations of oneDNN's API: in oneDNN 2.x a memory descriptor
// is a large struct passed by value whose layout only the headers know. Compiled against the
// installed headers, this file always agrees with the installed library, and Rust sees four
// functions over an opaque handle.
//
// A plan is one matmul of fixed shapes, strides, data types and epilogue, created once and run
// many times: dst (M×N, f32) = src (M×K) · weights (K×N) [+ bias (N)] [then ReLU]. Any operand
// may be strided (a transposed view is a stride swap). A plan is not thread-safe (its memory
// objects hold the last call's pointers): the Rust side gives each plan one owner at a time.
#include <stdio.h>
#include <string.h>
#include <stdlib.h>
#include <omp.h>
#include <dnnl.h>

typedef struct ks_matmul {
    dnnl_primitive_desc_t pd;
    dnnl_primitive_t prim;
    dnnl_stream_t stream;
    dnnl_memory_t src, weights, bias, dst, scratchpad;
    void *scratchpad_buffer;
    int has_bias;
} ks_matmul;

static dnnl_engine_t engine = NULL;

#define TRY(call, what)                                                                      \
    do {                                                                                     \
        dnnl_status_t status_ = (call);                                                      \
        if (status_ != dnnl_success) {                                                       \
            snprintf(error, error_len, "oneDNN %s failed with status %d", what, (int)status_); \
            goto fail;                                                                       \
        }                                                                                    \
    } while (0)

// The engine is made once, by whichever thread asks first (the Rust side serialises plan
// creation behind a lock, so no two threads race here).
static int ensure_engine(char *error, size_t error_len) {
    if (engine != NULL) return 0;
    dnnl_status_t status = dnnl_engine_create(&engine, dnnl_cpu, 0);
    if (status != dnnl_success) {
        snprintf(error, error_len, "oneDNN dnnl_engine_create(cpu) failed with status %d", (int)status);
        engine = NULL;
        return -1;
    }
    return 0;
}

static dnnl_data_type_t data_type(int bf16) { return bf16 ? dnnl_bf16 : dnnl_f32; }

void ks_matmul_destroy(ks_matmul *plan) {
    if (plan == NULL) return;
    if (plan->src) dnnl_memory_destroy(plan->src);
    if (plan->weights) dnnl_memory_destroy(plan->weights);
    if (plan->bias) dnnl_memory_destroy(plan->bias);
    if (plan->dst) dnnl_memory_destroy(plan->dst);
    if (plan->scratchpad) dnnl_memory_destroy(plan->scratchpad);
    free(plan->scratchpad_buffer);
    if (plan->stream) dnnl_stream_destroy(plan->stream);
    if (plan->prim) dnnl_primitive_destroy(plan->prim);
    if (plan->pd) dnnl_primitive_desc_destroy(plan->pd);
    free(plan);
}

// Strides are in elements: (row stride, column stride) of each operand's logical matrix.
ks_matmul *ks_matmul_create(int64_t m, int64_t n, int64_t k, int bf16_inputs,
                            int64_t src_rs, int64_t src_cs, int64_t wei_rs, int64_t wei_cs,
                            int64_t dst_rs, int64_t dst_cs, int with_bias, int relu,
                            char *error, size_t error_len) {
    ks_matmul *plan = calloc(1, sizeof(ks_matmul));
    dnnl_primitive_attr_t attr = NULL;
    dnnl_post_ops_t post_ops = NULL;
    if (plan == NULL) {
        snprintf(error, error_len, "out of memory");
        return NULL;
    }
    if (ensure_engine(error, error_len) != 0) goto fail;
    dnnl_dims_t src_dims = {m, k}, src_strides = {src_rs, src_cs};
    dnnl_dims_t wei_dims = {k, n}, wei_strides = {wei_rs, wei_cs};
    dnnl_dims_t dst_dims = {m, n}, dst_strides = {dst_rs, dst_cs};
    dnnl_dims_t bias_dims = {1, n}, bias_strides = {n, 1};
    dnnl_memory_desc_t src_md, wei_md, dst_md, bias_md;
    TRY(dnnl_memory_desc_init_by_strides(&src_md, 2, src_dims, data_type(bf16_inputs), src_strides), "source descriptor");
    TRY(dnnl_memory_desc_init_by_strides(&wei_md, 2, wei_dims, data_type(bf16_inputs), wei_strides), "weights descriptor");
    TRY(dnnl_memory_desc_init_by_strides(&dst_md, 2, dst_dims, dnnl_f32, dst_strides), "destination descriptor");
    TRY(dnnl_memory_desc_init_by_strides(&bias_md, 2, bias_dims, dnnl_f32, bias_strides), "bias descriptor");
    dnnl_matmul_desc_t desc;
    TRY(dnnl_matmul_desc_init(&desc, &src_md, &wei_md, with_bias ? &bias_md : NULL, &dst_md), "dnnl_matmul_desc_init");
    TRY(dnnl_primitive_attr_create(&attr), "dnnl_primitive_attr_create");
    // Each plan owns its scratch memory: with the library's shared scratchpad, plans run from
    // two threads at once (the twin critics) would share, and serialise on, one buffer.
    TRY(dnnl_primitive_attr_set_scratchpad_mode(attr, dnnl_scratchpad_mode_user), "scratchpad mode");
    if (relu) {
        TRY(dnnl_post_ops_create(&post_ops), "dnnl_post_ops_create");
        TRY(dnnl_post_ops_append_eltwise(post_ops, 1.0f, dnnl_eltwise_relu, 0.0f, 0.0f), "ReLU post-op");
        TRY(dnnl_primitive_attr_set_post_ops(attr, post_ops), "dnnl_primitive_attr_set_post_ops");
    }
    TRY(dnnl_primitive_desc_create(&plan->pd, &desc, attr, engine, NULL), "dnnl_primitive_desc_create(matmul)");
    TRY(dnnl_primitive_create(&plan->prim, plan->pd), "dnnl_primitive_create");
    TRY(dnnl_stream_create(&plan->stream, engine, dnnl_stream_default_flags), "dnnl_stream_create");
    TRY(dnnl_memory_create(&plan->src, &src_md, engine, DNNL_MEMORY_NONE), "source memory");
    TRY(dnnl_memory_create(&plan->weights, &wei_md, engine, DNNL_MEMORY_NONE), "weights memory");
    TRY(dnnl_memory_create(&plan->dst, &dst_md, engine, DNNL_MEMORY_NONE), "destination memory");
    if (with_bias) TRY(dnnl_memory_create(&plan->bias, &bias_md, engine, DNNL_MEMORY_NONE), "bias memory");
    const dnnl_memory_desc_t *scratch_md = dnnl_primitive_desc_query_md(plan->pd, dnnl_query_scratchpad_md, 0);
    size_t scratch_size = scratch_md ? dnnl_memory_desc_get_size(scratch_md) : 0;
    if (scratch_size > 0) {
        plan->scratchpad_buffer = aligned_alloc(64, (scratch_size + 63) / 64 * 64);
        if (plan->scratchpad_buffer == NULL) {
            snprintf(error, error_len, "out of memory for a scratchpad of %zu bytes", scratch_size);
            goto fail;
        }
        TRY(dnnl_memory_create(&plan->scratchpad, scratch_md, engine, plan->scratchpad_buffer), "scratchpad memory");
    }
    plan->has_bias = with_bias;
    if (post_ops) dnnl_post_ops_destroy(post_ops);
    dnnl_primitive_attr_destroy(attr);
    return plan;
fail:
    if (post_ops) dnnl_post_ops_destroy(post_ops);
    if (attr) dnnl_primitive_attr_destroy(attr);
    ks_matmul_destroy(plan);
    return NULL;
}

// The implementation oneDNN chose, e.g. "brg:avx512_core_amx_bf16".
const char *ks_matmul_implementation(const ks_matmul *plan) {
    const char *name = NULL;
    if (dnnl_primitive_desc_query(plan->pd, dnnl_query_impl_info_str, 0, &name) != dnnl_success || name == NULL) return "unknown";
    return name;
}

// Runs the plan on the given buffers, on the calling thread alone: the caller's threads (one
// run per core, or the two critics side by side) are the parallelism, so OpenMP must not start
// a team of its own inside each call.
int ks_matmul_execute(ks_matmul *plan, const void *src, const void *weights, const float *bias, float *dst) {
    static __thread int single_threaded = 0;
    if (!single_threaded) {
        omp_set_num_threads(1);
        single_threaded = 1;
    }
    if (dnnl_memory_set_data_handle(plan->src, (void *)src) != dnnl_success) return -1;
    if (dnnl_memory_set_data_handle(plan->weights, (void *)weights) != dnnl_success) return -2;
    if (dnnl_memory_set_data_handle(plan->dst, dst) != dnnl_success) return -3;
    dnnl_exec_arg_t args[5] = {{DNNL_ARG_SRC, plan->src}, {DNNL_ARG_WEIGHTS, plan->weights}, {DNNL_ARG_DST, plan->dst}};
    int nargs = 3;
    if (plan->has_bias) {
        if (dnnl_memory_set_data_handle(plan->bias, (void *)bias) != dnnl_success) return -4;
        args[nargs++] = (dnnl_exec_arg_t){DNNL_ARG_BIAS, plan->bias};
    }
    if (plan->scratchpad) args[nargs++] = (dnnl_exec_arg_t){DNNL_ARG_SCRATCHPAD, plan->scratchpad};
    dnnl_status_t status = dnnl_primitive_execute(plan->prim, plan->stream, nargs, args);
    if (status != dnnl_success) return (int)status;
    status = dnnl_stream_wait(plan->stream);
    return status == dnnl_success ? 0 : (int)status;
}

// The library's version, "major.minor.patch".
void ks_onednn_version(char *out, size_t len) {
    const dnnl_version_t *v = dnnl_version();
    snprintf(out, len, "%d.%d.%d", v->major, v->minor, v->patch);
}

// The most capable instruction set the library dispatches to here (a dnnl_cpu_isa_t).
int ks_onednn_effective_isa(void) { return (int)dnnl_get_effective_cpu_isa(); }
