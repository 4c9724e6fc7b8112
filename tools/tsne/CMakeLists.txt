# tools/tsne: Barnes-Hut t-SNE, the latents.csv reader and the scatter plot (rold tsne).
rold_add_library(rold_tsne
  SOURCES
    src/tsne.cc
    src/latents_csv.cc
    src/plot.cc
  PUBLIC_DEPS rold_shards
  PRIVATE_DEPS ${OpenCV_LIBS} Threads::Threads
)
